#include "dse/urdf/urdf_chain.hpp"

#include <gtest/gtest.h>

#include <unistd.h>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "dse/kinematics/fr3.hpp"
#include "kinematics/chain_samples.hpp"

namespace dse {
namespace {

std::string twoLinkRobot(const std::string& joint) {
  return "<robot name='r'><link name='a'/><link name='b'/>" + joint + "</robot>";
}

std::string revolute(const std::string& inner) {
  return twoLinkRobot("<joint name='j' type='revolute'><parent link='a'/><child link='b'/>" + inner + "</joint>");
}

constexpr const char* kLimit = "<limit lower='-1' upper='1' effort='1' velocity='2'/>";

// Runs f, returns what it printed to stderr.
template <class F>
std::string stderrOf(F&& f) {
  ::testing::internal::CaptureStderr();
  try {
    f();
  } catch (...) {
    (void)::testing::internal::GetCapturedStderr();
    throw;
  }
  return ::testing::internal::GetCapturedStderr();
}

TEST(UrdfChain, Fr3FileEqualsTheInCodeChainFrameByFrame) {
  const auto parsed = loadUrdfChain(fr3UrdfPath());
  const auto coded = fr3Chain();
  ASSERT_EQ(parsed.dof(), coded.dof());
  EXPECT_EQ(parsed.baseLink(), coded.baseLink());
  EXPECT_EQ(parsed.jointNames(), coded.jointNames());
  EXPECT_EQ(parsed.linkNames(), coded.linkNames());
  EXPECT_EQ(parsed.lowerLimits(), coded.lowerLimits());
  EXPECT_EQ(parsed.upperLimits(), coded.upperLimits());
  EXPECT_EQ(parsed.velocityLimits(), coded.velocityLimits());
  EXPECT_EQ(parsed.controlPointFrames(), coded.controlPointFrames());
  EXPECT_EQ(parsed.controlPointWeights(), coded.controlPointWeights());
  for (Index i = 0; i < coded.dof(); ++i) {
    EXPECT_LT(testing::maxAbs(parsed.parentFromJoint(i).matrix() - coded.parentFromJoint(i).matrix()), 1e-15);
    EXPECT_EQ(parsed.jointAxis(i), coded.jointAxis(i));
  }
  auto data_parsed = parsed.makeData();
  auto data_coded = coded.makeData();
  Rng rng(31);
  double worst = 0.0;
  for (int trial = 0; trial < 100; ++trial) {
    const Eigen::VectorXd q = testing::randomConfiguration(coded, rng);
    parsed.forwardKinematics(data_parsed, q);
    coded.forwardKinematics(data_coded, q);
    for (Index f = 0; f < coded.numFrames(); ++f)
      worst = std::max(
          worst, testing::maxAbs(parsed.linkPose(data_parsed, f).matrix() - coded.linkPose(data_coded, f).matrix()));
  }
  EXPECT_LT(worst, 1e-14);
}

TEST(UrdfChain, UrdfRpyIsRzRyRx) {
  const auto chain = parseUrdfChain(revolute(std::string("<origin xyz='1 2 3' rpy='0.1 0.2 0.3'/>") + kLimit));
  const Eigen::Matrix3d expected =
      (Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  EXPECT_LT(testing::maxAbs(chain.parentFromJoint(0).linear() - expected), 1e-15);
  EXPECT_EQ(chain.parentFromJoint(0).translation(), Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(chain.jointAxis(0), Eigen::Vector3d::UnitX()) << "URDF's default axis";
  EXPECT_EQ(chain.velocityLimits()[0], 2.0);
}

TEST(UrdfChain, MalformedDocumentsRaiseParseErrorWithoutPrinting) {
  const struct {
    const char* name;
    std::string xml;
    const char* expected;  // part of the message
  } cases[] = {
      {"not-xml.urdf", "this is <not xml", "not a valid URDF"},
      {"unknown-type.urdf", twoLinkRobot("<joint name='j' type='banana'><parent link='a'/><child link='b'/></joint>"),
       "no known type"},
      {"floating.urdf", twoLinkRobot("<joint name='j' type='floating'><parent link='a'/><child link='b'/></joint>"),
       "joint 'j': type floating is not supported"},
      {"planar.urdf", twoLinkRobot("<joint name='j' type='planar'><parent link='a'/><child link='b'/></joint>"),
       "joint 'j': type planar is not supported"},
      {"zero-axis.urdf", revolute(std::string("<axis xyz='0 0 0'/>") + kLimit),
       "joint 'j': <axis xyz=\"0 0 0\"> has zero length"},
      {"no-limit.urdf", revolute(""), "does not specify limits"},
      {"inverted-limit.urdf", revolute("<limit lower='1' upper='-1' effort='1' velocity='2'/>"), "lower > upper"},
      {"no-range.urdf", revolute("<limit effort='1' velocity='2'/>"), "gives no position range"},
      {"negative-velocity.urdf", revolute("<limit lower='-1' upper='1' effort='1' velocity='-2'/>"), "is negative"},
      {"missing-child.urdf",
       "<robot name='r'><link name='a'/><joint name='j' type='revolute'><parent link='a'/><child link='c'/>" +
           std::string(kLimit) + "</joint></robot>",
       "child link [c] of joint [j] not found"},
      {"nan-origin.urdf", revolute(std::string("<origin xyz='nan 0 0'/>") + kLimit), "Unable to parse component [nan]"},
      {"short-origin.urdf", revolute(std::string("<origin xyz='1 2'/>") + kLimit), "2 elements but 3 expected"},
      {"two-roots.urdf", "<robot name='r'><link name='a'/><link name='b'/></robot>", "Two root links"},
      {"single-link.urdf", "<robot name='r'><link name='a'/></robot>", "the base and tip are the same link 'a'"},
  };
  for (const auto& c : cases) {
    std::string message;
    const std::string printed = stderrOf([&] {
      try {
        (void)parseUrdfChain(c.xml, {}, c.name);
      } catch (const ParseError& e) {
        message = e.what();
      }
    });
    EXPECT_EQ(message.rfind(std::string(c.name) + ": ", 0), 0u) << c.name << ": " << message;
    EXPECT_NE(message.find(c.expected), std::string::npos) << c.name << ": " << message;
    EXPECT_EQ(printed, "") << c.name;
  }
}

TEST(UrdfChain, LimitsMayBeOptional) {
  const auto chain = parseUrdfChain(revolute("<limit effort='1' velocity='0'/>"), testing::urdfOptions("", "", false));
  EXPECT_TRUE(std::isinf(chain.lowerLimits()[0]) && std::isinf(chain.upperLimits()[0]));
  EXPECT_TRUE(std::isinf(chain.velocityLimits()[0]));
  EXPECT_THROW((void)parseUrdfChain(revolute("<limit effort='1' velocity='0'/>")), ParseError);
  EXPECT_THROW((void)parseUrdfChain(revolute("<limit lower='-1' upper='1' effort='1' velocity='0'/>")), ParseError);
  // lower > upper stays an error.
  EXPECT_THROW((void)parseUrdfChain(revolute("<limit lower='1' upper='0' effort='1' velocity='1'/>"),
                                    testing::urdfOptions("", "", false)),
               ParseError);
}

TEST(UrdfChain, MissingFileRaisesParseErrorNamingIt) {
  const std::filesystem::path missing = "/nonexistent/dse/robot.urdf";
  std::string message;
  const std::string printed = stderrOf([&] {
    try {
      (void)loadUrdfChain(missing);
    } catch (const ParseError& e) {
      message = e.what();
    }
  });
  EXPECT_NE(message.find("/nonexistent/dse/robot.urdf"), std::string::npos) << message;
  EXPECT_EQ(printed, "");
  EXPECT_THROW((void)loadUrdfChain(std::filesystem::temp_directory_path()), ParseError) << "a directory";
}

TEST(UrdfChain, BranchingTreeNeedsATip) {
  std::string message;
  try {
    (void)parseUrdfChain(testing::kMixedArmUrdf, {}, "mixed.urdf");
  } catch (const ParseError& e) {
    message = e.what();
  }
  EXPECT_NE(message.find("branches into the leaves 'side_link', 'tool'"), std::string::npos) << message;

  const auto to_tool = testing::mixedArm();
  EXPECT_EQ(to_tool.dof(), 6);
  EXPECT_EQ(to_tool.baseLink(), "base");
  EXPECT_EQ(to_tool.jointNames(), (std::vector<std::string>{"j1", "j2", "j3", "j4", "j5", "j6"}));
  EXPECT_EQ(to_tool.linkNames().back(), "tool");
  EXPECT_EQ(to_tool.jointType(1), JointType::kPrismatic);
  EXPECT_EQ(to_tool.jointType(2), JointType::kContinuous);
  EXPECT_LT((to_tool.jointAxis(2) - Eigen::Vector3d(0.3, -0.5, 0.8).normalized()).norm(), 1e-15);
  EXPECT_EQ(to_tool.jointAxis(5), -Eigen::Vector3d::UnitX()) << "normalised";

  const auto to_side = parseUrdfChain(testing::kMixedArmUrdf, testing::urdfOptions("", "side_link"));
  EXPECT_EQ(to_side.dof(), 1);
  EXPECT_EQ(to_side.linkNames(), (std::vector<std::string>{"l1", "side_link"}));
}

TEST(UrdfChain, BaseAndTipSelectASubchain) {
  const auto sub = parseUrdfChain(testing::kMixedArmUrdf, testing::urdfOptions("l2", "l5"));
  EXPECT_EQ(sub.baseLink(), "l2");
  EXPECT_EQ(sub.jointNames(), (std::vector<std::string>{"j3", "j4", "j5"}));
  // Below l2 the tree does not branch: the tip defaults to its single leaf.
  EXPECT_EQ(parseUrdfChain(testing::kMixedArmUrdf, testing::urdfOptions("l2", "")).linkNames().back(), "tool");

  const auto expectError = [](UrdfChainOptions options, const char* expected) {
    try {
      (void)parseUrdfChain(testing::kMixedArmUrdf, options, "mixed.urdf");
      ADD_FAILURE() << "expected ParseError: " << expected;
    } catch (const ParseError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  };
  expectError(testing::urdfOptions("nowhere", "tool"), "no link 'nowhere'");
  expectError(testing::urdfOptions("", "nowhere"), "no link 'nowhere'");
  expectError(testing::urdfOptions("l5", "l2"), "link 'l2' (tip) is not below link 'l5' (base)");
  expectError(testing::urdfOptions("side_link", "tool"), "is not below");
  expectError(testing::urdfOptions("l6", "tool"), "has no movable joint");
}

TEST(UrdfChain, ConsoleBridgeIsLeftAsItWas) {
  console_bridge::OutputHandler* before = console_bridge::getOutputHandler();
  console_bridge::setLogLevel(console_bridge::CONSOLE_BRIDGE_LOG_ERROR);
  EXPECT_THROW((void)parseUrdfChain("garbage"), ParseError);
  (void)testing::mixedArm();
  EXPECT_EQ(console_bridge::getOutputHandler(), before);
  EXPECT_EQ(console_bridge::getLogLevel(), console_bridge::CONSOLE_BRIDGE_LOG_ERROR);
  // Silenced by the user: the error text still reaches the exception.
  console_bridge::setLogLevel(console_bridge::CONSOLE_BRIDGE_LOG_NONE);
  try {
    (void)parseUrdfChain(revolute(""));
    ADD_FAILURE() << "expected ParseError";
  } catch (const ParseError& e) {
    EXPECT_NE(std::string(e.what()).find("does not specify limits"), std::string::npos) << e.what();
  }
  console_bridge::setLogLevel(console_bridge::CONSOLE_BRIDGE_LOG_WARN);
}

class ScopedEnv {
 public:
  ScopedEnv(const char* name, const std::string& value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old;
    ::setenv(name, value.c_str(), 1);
  }
  ~ScopedEnv() {
    if (old_.empty())
      ::unsetenv(name_);
    else
      ::setenv(name_, old_.c_str(), 1);
  }

 private:
  const char* name_;
  std::string old_;
};

TEST(Fr3UrdfPath, BundledFileAndEnvironmentOverride) {
  const std::filesystem::path bundled = fr3UrdfPath();
  EXPECT_EQ(bundled.filename(), "fr3.urdf");
  EXPECT_TRUE(std::filesystem::is_regular_file(bundled));

  const auto dir = std::filesystem::temp_directory_path() / ("dse_data_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir / "robots");
  std::filesystem::copy_file(bundled, dir / "robots" / "fr3.urdf", std::filesystem::copy_options::overwrite_existing);
  {
    ScopedEnv env("DSE_DATA_DIR", dir.string());
    EXPECT_EQ(fr3UrdfPath(), dir / "robots" / "fr3.urdf");
  }
  {
    ScopedEnv env("DSE_DATA_DIR", (dir / "nothing-here").string());
    EXPECT_EQ(fr3UrdfPath(), bundled) << "falls back to the compiled-in data directory";
  }
  std::filesystem::remove_all(dir);

  try {
    (void)detail::findDataFile("robots/fr3.urdf", {"/nonexistent/one", "/nonexistent/two"});
    ADD_FAILURE() << "expected IoError";
  } catch (const IoError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("/nonexistent/one/robots/fr3.urdf"), std::string::npos) << what;
    EXPECT_NE(what.find("/nonexistent/two/robots/fr3.urdf"), std::string::npos) << what;
  }
}

}  // namespace
}  // namespace dse
