#include "dse/io/npy.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "data/test_files.hpp"
#include "dse/rng.hpp"

namespace dse {
namespace {

using test::fixture;
using test::ramp;
using ::testing::HasSubstr;

// A version-1.0 file with the given header text (without the final newline) and data bytes.
std::string npyBytes(const std::string& header, const std::string& data = std::string(8, '\0')) {
  std::string out("\x93NUMPY\x01\x00", 8);
  const std::string text = header + "\n";
  out.push_back(static_cast<char>(text.size() & 0xFF));
  out.push_back(static_cast<char>(text.size() >> 8));
  return out + text + data;
}

std::string parseError(const std::string& bytes) {
  try {
    (void)parseNpy(bytes, "test.npy");
  } catch (const ParseError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no ParseError";
  return {};
}

template <class T>
bool sameBits(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

TEST(Npy, ReadsNumPyFloat64AndFloat32Trajectories) {
  for (const char* name : {"trajectories_f64.npy", "trajectories_f32.npy"}) {
    const NpyArray a = readNpy(fixture(name));
    EXPECT_EQ(a.shape(), (NpyArray::Shape{2, 3, 4})) << name;
    EXPECT_EQ(a.dtype(), name[14] == '6' ? NpyDtype::kFloat64 : NpyDtype::kFloat32);
    const Batch<double> b = a.toBatch<double>();
    ASSERT_EQ(b.rows(), 2);
    ASSERT_EQ(b.cols(), 12);
    for (Index i = 0; i < b.size(); ++i) EXPECT_EQ(b.data()[i], ramp(i)) << name << " element " << i;
  }
  EXPECT_EQ(readNpy(fixture("trajectories_f32.npy")).values<float>()[23], 18.0f / 8.0f);
}

TEST(Npy, ReadsOneDimensionalScalarAndNewerVersions) {
  const NpyArray v = readNpy(fixture("vector_1d.npy"));
  EXPECT_EQ(v.shape(), (NpyArray::Shape{5}));
  EXPECT_EQ(v.shapeString(), "(5,)");
  EXPECT_EQ(v.values<double>(), (std::vector<double>{-5.0 / 8, -4.0 / 8, -3.0 / 8, -2.0 / 8, -1.0 / 8}));
  EXPECT_EQ(v.toBatch<double>().rows(), 5);
  EXPECT_EQ(v.toBatch<double>().cols(), 1);

  const NpyArray s = readNpy(fixture("scalar_0d.npy"));
  EXPECT_EQ(s.rank(), 0);
  EXPECT_EQ(s.shapeString(), "()");
  EXPECT_EQ(s.values<double>(), std::vector<double>{2.5});

  for (const char* name : {"version2.npy", "version3.npy"}) {
    const NpyArray a = readNpy(fixture(name));
    EXPECT_EQ(a.shape(), (NpyArray::Shape{2, 3})) << name;
    for (std::size_t i = 0; i < 6; ++i) EXPECT_EQ(a.values<double>()[i], ramp(static_cast<long>(i))) << name;
  }
}

TEST(Npy, TransposesFortranOrderIntoCOrder) {
  const NpyArray a = readNpy(fixture("fortran_2d.npy"));
  EXPECT_EQ(a.shape(), (NpyArray::Shape{2, 3}));
  for (std::size_t i = 0; i < 6; ++i) EXPECT_EQ(a.values<double>()[i], ramp(static_cast<long>(i)));

  // Rank 3: C index (i, k, j) = 12 i + 4 k + j.
  const NpyArray b = readNpy(fixture("fortran_3d.npy"));
  EXPECT_EQ(b.shape(), (NpyArray::Shape{2, 3, 4}));
  ASSERT_EQ(b.dtype(), NpyDtype::kFloat32);
  for (std::size_t i = 0; i < 24; ++i) EXPECT_EQ(b.values<float>()[i], ramp(static_cast<long>(i))) << i;
}

TEST(Npy, RejectsBigEndianAndUnsupportedDtypesFromNumPy) {
  try {
    (void)readNpy(fixture("big_endian.npy"));
    FAIL() << "no ParseError";
  } catch (const ParseError& e) {
    EXPECT_THAT(e.what(), HasSubstr("big_endian.npy"));
    EXPECT_THAT(e.what(), HasSubstr("'>f8' is big-endian"));
  }
  try {
    (void)readNpy(fixture("int32.npy"));
    FAIL() << "no ParseError";
  } catch (const ParseError& e) {
    EXPECT_THAT(e.what(), HasSubstr("int32.npy"));
    EXPECT_THAT(e.what(), HasSubstr("unsupported dtype '<i4'"));
  }
}

TEST(Npy, Float64RoundTripIsBitExact) {
  // Every bit pattern is data to .npy, NaN payloads, signed zeros and subnormals included.
  Rng rng(7);
  std::vector<double> values(2 * 5 * 7);
  for (auto& v : values) v = std::bit_cast<double>(rng());
  values[0] = -0.0, values[1] = std::numeric_limits<double>::denorm_min(), values[2] = 0.1;
  values[3] = std::numeric_limits<double>::max(), values[4] = -std::numeric_limits<double>::infinity();
  const NpyArray a({2, 5, 7}, values);
  const NpyArray b = parseNpy(serializeNpy(a));
  EXPECT_EQ(b.shape(), a.shape());
  ASSERT_EQ(b.dtype(), NpyDtype::kFloat64);
  EXPECT_TRUE(sameBits(b.values<double>(), values));
}

TEST(Npy, Float32RoundTripIsBitExactThroughFiles) {
  test::ScratchDirectory dir;
  Rng rng(8);
  std::vector<float> values(3 * 4);
  for (auto& v : values) v = std::bit_cast<float>(static_cast<std::uint32_t>(rng()));
  values[0] = -0.0f;
  writeNpy(dir / "a.npy", NpyArray({3, 4}, values));
  const NpyArray b = readNpy(dir / "a.npy");
  EXPECT_EQ(b.shape(), (NpyArray::Shape{3, 4}));
  ASSERT_EQ(b.dtype(), NpyDtype::kFloat32);
  EXPECT_TRUE(sameBits(b.values<float>(), values));
}

TEST(Npy, WritesWhatNumPyWrites) {
  // np.save of np.arange(24.).reshape(2, 3, 4) / 8 - 5 / 8 gave the fixture byte for byte.
  Batch<double> m(2, 12);
  for (Index i = 0; i < m.size(); ++i) m.data()[i] = ramp(i);
  EXPECT_EQ(serializeNpy(NpyArray::fromMatrix(m, {2, 3, 4})), readFile(fixture("trajectories_f64.npy")));
  EXPECT_EQ(serializeNpy(NpyArray::fromMatrix(m.cast<float>().eval(), {2, 3, 4})),
            readFile(fixture("trajectories_f32.npy")));
  // Data starts on a 64-byte boundary; the header ends with a newline.
  const std::string bytes = serializeNpy(NpyArray::scalar(1.0));
  EXPECT_EQ((bytes.size() - 8) % 64, 0u);
  EXPECT_EQ(bytes[bytes.size() - 9], '\n');
}

TEST(Npy, MatrixHelpersKeepRowMajorOrder) {
  test::ScratchDirectory dir;
  Eigen::MatrixXd column_major(2, 3);
  column_major << 1, 2, 3, 4, 5, 6;
  writeNpy(dir / "m.npy", column_major);
  EXPECT_EQ(readNpy(dir / "m.npy").values<double>(), (std::vector<double>{1, 2, 3, 4, 5, 6}));
  const Batch<float> f = readNpyBatch<float>(dir / "m.npy");
  EXPECT_EQ(f.rows(), 2);
  EXPECT_EQ(f(1, 0), 4.0f);
  EXPECT_THROW((void)NpyArray::fromMatrix(column_major, {4, 2}), DimensionMismatch);
}

TEST(Npy, UnicodeStringsRoundTripAndMatchNumPy) {
  const NpyArray a({3}, std::vector<std::string>{"fr3_joint1", "", "Größe ✓"});
  const NpyArray b = parseNpy(serializeNpy(a));
  EXPECT_EQ(b.dtype(), NpyDtype::kUnicode);
  EXPECT_EQ(b.values<std::string>(), a.values<std::string>());
  EXPECT_THAT(serializeNpy(a), HasSubstr("'descr': '<U10'"));
  EXPECT_THROW((void)serializeNpy(NpyArray::string("bad \xC3")), InvalidArgument);
  EXPECT_THROW((void)serializeNpy(NpyArray::string(std::string("a\0b", 3))), InvalidArgument);
  EXPECT_THROW((void)b.values<double>(), InvalidArgument);
  EXPECT_THROW((void)b.toBatch<double>(), InvalidArgument);
}

TEST(Npy, HeaderDictAcceptsAnyKeyOrderWhitespaceAndTrailingComma) {
  const std::string one("\x00\x00\x00\x00\x00\x00\xf0\x3f", 8);  // 1.0 little-endian
  for (const std::string header : {
           "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), }",
           "{'shape': (1,), 'descr': '<f8', 'fortran_order': False}",
           "{ \"fortran_order\" : False ,\n 'shape':(1 , ) ,'descr':'=f8' , }    ",
           "{'descr': '|f8', 'fortran_order': True, 'shape': (1, 1,)}",
           "{'descr': '<f8', 'fortran_order': False, 'shape': (), }",
       }) {
    const NpyArray a = parseNpy(npyBytes(header, one));
    EXPECT_EQ(a.values<double>(), std::vector<double>{1.0}) << header;
  }
  EXPECT_EQ(parseNpy(npyBytes("{'descr': '<f4', 'fortran_order': False, 'shape': (0, 5)}", "")).size(), 0);
}

TEST(Npy, MalformedHeaderDictIsAParseErrorWithTheByteOffset) {
  const std::string kGood = "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), }";
  const std::pair<std::string, const char*> cases[] = {
      {"{'descr': '<f8', 'fortran_order': False}", "no 'shape' key"},
      {"{'descr': '<f8', 'descr': '<f8', 'fortran_order': False, 'shape': (1,)}", "appears twice"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'extra': 1}", "unexpected key 'extra'"},
      {"{'descr': '<f8', 'fortran_order': false, 'shape': (1,)}", "must be True or False"},
      {"{'descr': '<f8', 'fortran_order': Falsey, 'shape': (1,)}", "must be True or False"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (1)}", "is an int, not a tuple"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': [1]}", "as a tuple"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (-1,)}", "non-negative"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (01,)}", "leading zero"},
      {"{'descr': '<f8' 'fortran_order': False, 'shape': (1,)}", "expected ',' or '}'"},
      {"{'descr' '<f8', 'fortran_order': False, 'shape': (1,)}", "expected ':'"},
      {"{'descr': '<f8, 'fortran_order': False, 'shape': (1,)}", "unsupported dtype '<f8, '"},
      {"{'descr': '<f\\x38', 'fortran_order': False, 'shape': (1,)}", "escape"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (1,)} x", "unexpected text"},
      {"'descr': '<f8', 'fortran_order': False, 'shape': (1,)", "expected the header dict"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (1,)", "expected ',' or '}' after the value of 'shape'"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'descr", "unterminated string"},
  };
  for (const auto& [header, expected] : cases) {
    const std::string what = parseError(npyBytes(header));
    EXPECT_THAT(what, HasSubstr(expected)) << header;
    EXPECT_THAT(what, HasSubstr("test.npy: malformed .npy header at byte ")) << header;
  }
  // The offset is counted from the start of the file: the unexpected key begins at byte 10 + 57.
  EXPECT_THAT(parseError(npyBytes("{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'x': 1}")),
              HasSubstr("at byte 66: unexpected key 'x'"));
  // The header must end with its newline.
  std::string no_newline = npyBytes(kGood);
  no_newline[10 + kGood.size()] = ' ';
  EXPECT_THAT(parseError(no_newline), HasSubstr("does not end with a newline"));
}

TEST(Npy, UnsupportedDtypesAndBigEndianAreParseErrors) {
  for (const char* descr : {"<i8", "<f2", "<c16", "|b1", "<U0", "<U", "f8x", "O"}) {
    const std::string what =
        parseError(npyBytes(std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': (1,)}"));
    EXPECT_THAT(what, HasSubstr("unsupported dtype")) << descr;
  }
  EXPECT_THAT(parseError(npyBytes("{'descr': [('x', '<f8')], 'fortran_order': False, 'shape': (1,)}")),
              HasSubstr("quoted string"));
  for (const char* descr : {">f8", ">f4", ">U3"})
    EXPECT_THAT(parseError(npyBytes(std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': (1,)}")),
                HasSubstr("big-endian"))
        << descr;
}

TEST(Npy, WrongMagicAndVersionAreParseErrors) {
  std::string bytes = readFile(fixture("trajectories_f64.npy"));
  std::string wrong = bytes;
  wrong[1] = 'M';
  EXPECT_THAT(parseError(wrong), HasSubstr("not a .npy file"));
  EXPECT_THAT(parseError("PK\x03\x04 zip"), HasSubstr("not a .npy file"));
  wrong = bytes;
  wrong[6] = 4;
  EXPECT_THAT(parseError(wrong), HasSubstr("unsupported .npy format version 4.0"));
}

TEST(Npy, TruncatedHeaderAndDataAreParseErrors) {
  const std::string bytes = readFile(fixture("trajectories_f64.npy"));  // 128-byte header, 192 data
  EXPECT_THAT(parseError(bytes.substr(0, 9)), HasSubstr("the header length"));
  EXPECT_THAT(parseError(bytes.substr(0, 60)),
              HasSubstr("truncated at byte 10: the header needs 118 bytes, only 50 remain"));
  EXPECT_THAT(parseError(bytes.substr(0, 200)), HasSubstr("needs 192 bytes of data, the file has 72 (truncated)"));
  EXPECT_THAT(parseError(bytes + "x"), HasSubstr("the file has 193 (trailing bytes)"));
  // Every cut of the file, and every one-byte change of its header (padding included), is a ParseError.
  for (std::size_t n = 0; n < bytes.size(); ++n) EXPECT_THROW((void)parseNpy(bytes.substr(0, n)), ParseError) << n;
  for (std::size_t i = 0; i < 128; ++i) {
    std::string changed = bytes;
    changed[i] = static_cast<char>(changed[i] ^ 0x5A);
    EXPECT_THROW((void)parseNpy(changed), ParseError) << "byte " << i;
  }
}

TEST(Npy, HostileShapeIsAParseErrorNotAnAllocation) {
  // 10^15 float64 elements (8 PB) declared over 8 bytes of data.
  EXPECT_THAT(parseError(npyBytes("{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000000,)}")),
              HasSubstr("needs 8000000000000000 bytes of data, the file has 8 (truncated)"));
  // A product that overflows 64 bits, and a dimension that does not fit in them.
  EXPECT_THAT(parseError(npyBytes("{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296, 16)}")),
              HasSubstr("needs more than 2^64 bytes"));
  EXPECT_THAT(parseError(npyBytes("{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999999999999,)}")),
              HasSubstr("does not fit in 64 bits"));
  EXPECT_THAT(parseError(npyBytes("{'descr': '<U1000000000', 'fortran_order': False, 'shape': (1000000,)}")),
              HasSubstr("shape (1000000,) of unicode needs 4000000000000000 bytes of data, the file has 8"));
  // Zero elements need no data, whatever the other dimensions say.
  EXPECT_EQ(parseNpy(npyBytes("{'descr': '<f8', 'fortran_order': False, 'shape': (0, 1000000000000000)}", "")).size(),
            0);
}

TEST(Npy, ConstructorChecksShapeAgainstValues) {
  EXPECT_THROW(NpyArray({2, 3}, std::vector<double>(5)), DimensionMismatch);
  EXPECT_THROW(NpyArray({-1}, std::vector<double>{}), InvalidArgument);
  EXPECT_THROW(NpyArray(NpyArray::Shape(65, 1), std::vector<double>(1)), InvalidArgument);
  EXPECT_NO_THROW(NpyArray(NpyArray::Shape(64, 1), std::vector<double>(1)));
  EXPECT_EQ(NpyArray().size(), 0);
}

TEST(Npy, MissingFileIsAnIoError) {
  EXPECT_THROW((void)readNpy(fixture("no_such_file.npy")), IoError);
  EXPECT_THROW((void)readNpy(fixture("")), IoError);  // a directory
}

}  // namespace
}  // namespace dse
