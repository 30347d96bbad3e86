// Link meshes in the viewer: STL files read (binary and ASCII, every malformed file a ParseError
// naming where), found from a URDF (package://, file://, relative; a mesh that is missing or not
// an STL is a note and the link a capsule), fixed to the chain frame their link moves with, and
// posed in the scene at every waypoint with the orientation forward kinematics gives.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "dse/io/atomic_file.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/kinematics/joint_spec.hpp"
#include "dse/urdf/stl_mesh.hpp"
#include "dse/urdf/urdf_chain.hpp"
#include "dse/urdf/urdf_meshes.hpp"
#include "dse/view/view_mesh.hpp"
#include "dse/view/view_scene.hpp"
#include "dse/view/view_scene_json.hpp"
#include "error_message.hpp"
#include "scratch_directory.hpp"

namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using Triangle = std::array<Eigen::Vector3f, 3>;

using dse_tests::messageOf;

// A tetrahedron of 0.1 m edges along the axes, its faces counter-clockwise seen from outside.
std::vector<Triangle> tetrahedron() {
  const Eigen::Vector3f a(0, 0, 0), b(0.1f, 0, 0), c(0, 0.1f, 0), d(0, 0, 0.1f);
  return {{a, c, b}, {a, b, d}, {a, d, c}, {b, c, d}};
}

std::string binaryStl(const std::vector<Triangle>& triangles, const std::string& header = "dse test") {
  std::string out = header;
  out.resize(80, '\0');
  dse::appendLittleEndian(out, static_cast<std::uint32_t>(triangles.size()));
  for (const Triangle& t : triangles) {
    const Eigen::Vector3f n = (t[1] - t[0]).cross(t[2] - t[0]).normalized();
    for (int c = 0; c < 3; ++c) dse::appendLittleEndian(out, n[c]);
    for (const Eigen::Vector3f& v : t)
      for (int c = 0; c < 3; ++c) dse::appendLittleEndian(out, v[c]);
    dse::appendLittleEndian(out, std::uint16_t{0});
  }
  return out;
}

std::string asciiStl(const std::vector<Triangle>& triangles) {
  std::string out = "solid tetra made by the test\n";
  for (const Triangle& t : triangles) {
    out += "  facet normal 0 0 1\n    outer loop\n";
    for (const Eigen::Vector3f& v : t) out += dse::formatMessage("      vertex ", v.x(), " ", v.y(), " ", v.z(), "\n");
    out += "    endloop\n  endfacet\n";
  }
  return out + "endsolid tetra\n";
}

void writeFile(const std::filesystem::path& path, const std::string& bytes) {
  std::filesystem::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

// Every triangle of `mesh` has the corners of `triangles`, in order.
void expectTriangles(const dse::TriangleMesh& mesh, const std::vector<Triangle>& triangles) {
  ASSERT_EQ(mesh.triangleCount(), static_cast<dse::Index>(triangles.size()));
  for (std::size_t t = 0; t < triangles.size(); ++t)
    for (int c = 0; c < 3; ++c)
      EXPECT_EQ(mesh.vertices.col(mesh.triangles(c, static_cast<dse::Index>(t))), triangles[t][c])
          << "triangle " << t << ", corner " << c;
}

TEST(StlMesh, BinaryAndAsciiGiveTheSameWeldedMesh) {
  const std::vector<Triangle> tetra = tetrahedron();
  const dse::TriangleMesh binary = dse::parseStl(binaryStl(tetra), "tetra.stl");
  ASSERT_EQ(binary.vertexCount(), 4);  // 12 corners welded into the 4 vertices, in the order first seen
  EXPECT_EQ(binary.vertices.col(0), tetra[0][0]);
  EXPECT_EQ(binary.vertices.col(1), tetra[0][1]);
  EXPECT_EQ(binary.vertices.col(2), tetra[0][2]);
  EXPECT_EQ(binary.vertices.col(3), tetra[1][2]);
  expectTriangles(binary, tetra);
  const dse::TriangleMesh ascii = dse::parseStl(asciiStl(tetra), "tetra_ascii.stl");
  EXPECT_EQ(ascii.vertices, binary.vertices);
  EXPECT_EQ(ascii.triangles, binary.triangles);
  // A binary header may start with "solid": the size decides.
  const dse::TriangleMesh solid_header = dse::parseStl(binaryStl(tetra, "solid but binary"), "b.stl");
  EXPECT_EQ(solid_header.triangles, binary.triangles);
  // Keywords in any case, a '+' sign, nan normals, two solids in one file.
  const dse::TriangleMesh loose = dse::parseStl(
      "SOLID a\nFacet Normal nan nan nan\nouter loop\nvertex +0 0 0\nvertex 0 0.1 0\nvertex 0.1 0 0\nendloop\n"
      "endfacet\nendsolid a\nsolid b\nfacet normal 0 0 1 outer loop vertex 0 0 0 vertex 0.1 0 0 vertex 0 0 0.1 "
      "endloop endfacet endsolid b",
      "loose.stl");
  expectTriangles(loose, {tetra[0], tetra[1]});
  EXPECT_EQ(dse::parseStl(binaryStl({})).triangleCount(), 0);
}

TEST(StlMesh, MalformedFilesAreParseErrorsNamingWhere) {
  const std::string good = binaryStl(tetrahedron());
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl(good.substr(0, good.size() - 10), "cut.stl"); }),
              HasSubstr("cut.stl: offset 80: the triangle count 4 needs 84 + 50 * 4 = 284 bytes, the file has 274 "
                        "(truncated, or not an STL)"));
  std::string huge = good;  // a count far beyond the file: refused before anything is allocated
  huge[80] = huge[81] = huge[82] = huge[83] = '\xff';
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl(huge, "huge.stl"); }),
              HasSubstr("huge.stl: offset 80: the triangle count 4294967295 needs 84 + 50 * 4294967295 = "
                        "214748364834 bytes, the file has 284"));
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl("just text", "short.stl"); }),
              HasSubstr("short.stl: 9 bytes, not an STL"));
  std::string nan = good;
  const float not_a_number = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(nan.data() + 84 + 50 * 2 + 12 + 4, &not_a_number, 4);  // triangle 2, vertex 0, y
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl(nan, "nan.stl"); }),
              HasSubstr("nan.stl: offset 200 (triangle 2, vertex 0): coordinate nan is not finite"));
  // ASCII garbage: a line and the token that is wrong.
  const std::string banana = "solid x\nfacet normal 0 0 1\n outer loop\n  vertex 1 2 banana\n";
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl(banana, "banana.stl"); }),
              HasSubstr("banana.stl: line 4: expected a vertex coordinate, found 'banana'"));
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl("solid x\nfacet normal 0 0 1\n", "end.stl"); }),
              HasSubstr("end.stl: line 3: the file ends where 'outer' is expected"));
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl("solid x\nfacet normal 0 0 1\n", "end.stl"); }),
              Not(HasSubstr("as a binary STL")));  // too short to be one
  const std::string unended = asciiStl(tetrahedron()).substr(0, asciiStl(tetrahedron()).rfind("endsolid"));
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl(unended, "open.stl"); }),
              HasSubstr("open.stl: line 30: the file ends where 'facet' or 'endsolid' is expected (it starts with "
                        "\"solid\" but is no ASCII STL; as a binary STL, offset 80: the triangle count"));
  EXPECT_THAT(messageOf<dse::ParseError>(
                  [&] { (void)dse::parseStl("solid x\nfacet normal 0 0 1 outer loop vertex 1e99 0 0", "big.stl"); }),
              HasSubstr("big.stl: line 2: a vertex coordinate '1e99' is not a finite float"));
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl("solid x\nfacet\x01\x02 normal", "bin.stl"); }),
              HasSubstr("bin.stl: line 2: expected 'facet' or 'endsolid', found 'facet\?\?'"));
  const std::string text(200, 'x');  // not "solid", not binary: the count is text
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::parseStl(text, "x.stl"); }),
              HasSubstr("x.stl: offset 80: the triangle count 2021161080 needs"));
  const dse::test::ScratchDirectory dir;
  EXPECT_THAT(messageOf<dse::IoError>([&] { (void)dse::readStl(dir / "none.stl"); }), HasSubstr("none.stl"));
}

// A small robot: the base (a COLLADA mesh, which is not read), the upper arm (an STL tetrahedron
// of its package, at an origin and scaled), the lower arm (no visual: a capsule) and the tool fixed
// below it (an STL file by file://), which is the chain's tip.
std::string testRobot(const std::string& tool_uri,
                      const std::string& upper_uri = "package://testbot/meshes/tetra.stl") {
  return R"(<?xml version="1.0"?>
<robot name="testbot">
  <link name="base"><visual><geometry><mesh filename="package://testbot/meshes/base.dae"/></geometry></visual></link>
  <link name="upper">
    <visual><origin xyz="0.01 0.02 0.03" rpy="0.1 0.2 0.3"/>
      <geometry><mesh filename=")" +
         upper_uri + R"(" scale="2 2 2"/></geometry></visual>
  </link>
  <link name="lower"/>
  <link name="tool"><visual><geometry><mesh filename=")" +
         tool_uri + R"("/></geometry></visual></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="upper"/><child link="lower"/><origin xyz="0 0 0.4" rpy="0 0.3 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="fix" type="fixed"><parent link="lower"/><child link="tool"/>
    <origin xyz="0.05 0 0.2" rpy="0 0 0.5"/></joint>
</robot>)";
}

struct TestRobotFiles {
  std::filesystem::path urdf, tool;
};

TestRobotFiles writeTestRobot(const std::filesystem::path& dir) {
  TestRobotFiles files{dir / "testbot" / "urdf" / "robot.urdf", dir / "other place" / "tool.stl"};
  writeFile(dir / "testbot" / "meshes" / "tetra.stl", binaryStl(tetrahedron()));
  std::vector<Triangle> tool = tetrahedron();
  for (Triangle& t : tool)
    for (Eigen::Vector3f& v : t) v = 0.5f * v + Eigen::Vector3f(0, 0, 0.01f);
  writeFile(files.tool, asciiStl(tool));
  std::string escaped = files.tool.string();  // the space as %20, as a file:// URI has it
  escaped.replace(escaped.find(' '), 1, "%20");
  writeFile(files.urdf, testRobot("file://" + escaped));
  return files;
}

Eigen::Isometry3d frameTransform(const dse::SerialChain<double>::Data& data, dse::Index frame) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  if (frame >= 0) {
    pose.linear() = data.frame_rotation[static_cast<std::size_t>(frame)];
    pose.translation() = data.frame_position.col(frame);
  }
  return pose;
}

TEST(UrdfMeshes, TheChainsStlMeshesAreFoundAndFixedToTheirFrames) {
  const dse::test::ScratchDirectory dir;
  const TestRobotFiles files = writeTestRobot(dir.path());
  const auto chain = dse::loadUrdfChain(files.urdf);
  ASSERT_EQ(chain.dof(), 2);
  const dse::LinkMeshes meshes = dse::loadUrdfMeshes(files.urdf, chain);
  ASSERT_EQ(meshes.meshes.size(), 2u);
  const dse::LinkMesh& upper = meshes.meshes[0];
  EXPECT_EQ(upper.link, "upper");
  EXPECT_EQ(upper.frame, 0);
  EXPECT_EQ(std::filesystem::path(upper.file), dir / "testbot" / "meshes" / "tetra.stl");
  EXPECT_EQ(upper.scale, Eigen::Vector3d(2, 2, 2));
  EXPECT_LT(
      (upper.frame_from_mesh.matrix() - dse::originFromXyzRpy({0.01, 0.02, 0.03}, {0.1, 0.2, 0.3}).matrix()).norm(),
      1e-12);
  expectTriangles(upper.mesh, tetrahedron());
  const dse::LinkMesh& tool = meshes.meshes[1];
  EXPECT_EQ(tool.link, "tool");
  EXPECT_EQ(tool.frame, 1);  // moves with the lower arm, at the fixed joint's origin
  EXPECT_LT((tool.frame_from_mesh.matrix() - dse::originFromXyzRpy({0.05, 0, 0.2}, {0, 0, 0.5}).matrix()).norm(),
            1e-12);
  EXPECT_EQ(std::filesystem::path(tool.file), files.tool);
  EXPECT_EQ(tool.mesh.vertices.col(1), Eigen::Vector3f(0, 0.05f, 0.01f));
  ASSERT_EQ(meshes.notes.size(), 1u);
  EXPECT_EQ(meshes.notes[0].link, "base");
  EXPECT_EQ(meshes.notes[0].text, "visual 0: package://testbot/meshes/base.dae is COLLADA (only STL meshes are read)");

  // The scene poses each mesh's point at every waypoint: positions and orientations are FK's.
  dse::ViewScene scene(chain, "testbot", meshes);
  ASSERT_EQ(scene.meshes().size(), 2u);
  EXPECT_EQ(scene.meshes()[0].mesh.vertices, upper.mesh.vertices);
  EXPECT_EQ(scene.posedPoints(), (std::vector<dse::Index>{1, 2}));  // the upper and lower arms' frames
  dse::Batch<double> q(2, 3 * 2);
  q << 0.0, 0.0, 0.7, -0.4, -2.5, 1.9,  //
      1.2, 0.3, -0.1, 2.0, 0.4, -1.1;
  scene.addGroup("demos", q);
  auto data = chain.makeData();
  for (dse::Index r = 0; r < 2; ++r) {
    const dse::ViewTrajectory& t = scene.groups()[0].trajectories[static_cast<std::size_t>(r)];
    ASSERT_EQ(t.orientations.cols(), 3 * 2);
    for (dse::Index k = 0; k < 3; ++k) {
      const Eigen::VectorXd qk = q.row(r).segment(2 * k, 2).transpose();
      chain.forwardKinematics(data, qk);
      for (std::size_t i = 0; i < 2; ++i) {
        const dse::Index point = scene.posedPoints()[i];
        const Eigen::Isometry3d fk = frameTransform(data, point - 1);
        const Eigen::Vector4d coeffs = t.orientations.col(k * 2 + static_cast<dse::Index>(i));
        EXPECT_NEAR(coeffs.norm(), 1.0, 1e-12);
        EXPECT_GE(coeffs.w(), 0.0);
        const Eigen::Matrix3d rotation = Eigen::Quaterniond(coeffs).toRotationMatrix();
        EXPECT_LT((rotation - fk.linear()).norm(), 1e-12) << "trajectory " << r << ", waypoint " << k;
        EXPECT_LT((t.points.col(k * scene.pointsPerStep() + point) - fk.translation()).norm(), 1e-12);
      }
      // The tool is the tip: its mesh's pose (its point's pose times its offset) is the tip's pose.
      Eigen::Isometry3d lower = Eigen::Isometry3d::Identity();
      lower.linear() = Eigen::Quaterniond(Eigen::Vector4d(t.orientations.col(k * 2 + 1))).toRotationMatrix();
      lower.translation() = t.points.col(k * scene.pointsPerStep() + 2);
      EXPECT_LT(((lower * tool.frame_from_mesh).matrix() - chain.tipPose(data, qk).matrix()).norm(), 1e-12);
    }
  }

  // The page's JSON: the meshes (their vertices as base64 float32), the posed points, a quaternion
  // per posed point and waypoint, the note.
  const std::string json = dse::viewSceneJson(scene);
  EXPECT_THAT(json, HasSubstr(R"("points":["base","upper","lower","tool"],"posed":[1,2],"meshes":[{"link":"upper",)"
                              R"("point":1,"file":"tetra.stl","origin":[0.01,0.02,0.03,)"));
  EXPECT_THAT(json, HasSubstr(R"("scale":[2,2,2],"vertexCount":4,"triangleCount":4,"index":"uint16","vertices":")"));
  std::string vertex_bytes;
  for (dse::Index k = 0; k < 12; ++k) dse::appendLittleEndian(vertex_bytes, upper.mesh.vertices.data()[k]);
  std::string encoded;
  dse::detail::appendJsonBase64(encoded, vertex_bytes);
  EXPECT_THAT(json, HasSubstr(R"("vertices":)" + encoded + R"(,"triangles":"AAABAAIAAAACAAMAAAADAAEAAgABAAMA"})"));
  EXPECT_THAT(json, HasSubstr(R"("notes":[["base","visual 0: package://testbot/meshes/base.dae is COLLADA)"));
  EXPECT_THAT(json, HasSubstr(R"("quat":[0,0,0,1,0,0.14944,0,0.98877,)"));  // waypoint 0: j2 = 0, pitch 0.3
}

TEST(UrdfMeshes, AMissingOrUnreadMeshLeavesACapsuleAndANote) {
  const dse::test::ScratchDirectory dir;
  const auto package = dir / "packages" / "testbot";  // in no folder above the URDF
  writeFile(package / "meshes" / "tetra.stl", binaryStl(tetrahedron()));
  const auto urdf = dir / "elsewhere" / "robot.urdf";
  writeFile(urdf, testRobot("tool.obj"));
  const auto chain = dse::loadUrdfChain(urdf);
  const dse::LinkMeshes none = dse::loadUrdfMeshes(urdf, chain);
  EXPECT_TRUE(none.meshes.empty());
  ASSERT_EQ(none.notes.size(), 3u);
  EXPECT_EQ(none.notes[1].link, "upper");
  EXPECT_EQ(none.notes[1].text,
            "visual 0: package://testbot/meshes/tetra.stl: not found: no package folder 'testbot' "
            "holding meshes/tetra.stl in or above " +
                (dir / "elsewhere").string() + " (more folders: dse-view --mesh-path, UrdfMeshOptions::search_path)");
  const dse::LinkMeshes elsewhere = dse::loadUrdfMeshes(urdf, chain, {{dir / "none"}});
  EXPECT_THAT(elsewhere.notes[1].text,
              HasSubstr("in or above " + (dir / "elsewhere").string() + ", nor in " + (dir / "none").string()));
  EXPECT_EQ(none.notes[2].text, "visual 0: tool.obj is Wavefront OBJ (only STL meshes are read)");
  // Without meshes, the scene keeps no orientation and the page's JSON has no mesh fields, only the notes.
  dse::ViewScene scene(chain, "no meshes", none);
  EXPECT_TRUE(scene.posedPoints().empty());
  scene.addGroup("g", dse::Batch<double>::Zero(1, 4));
  EXPECT_EQ(scene.groups()[0].trajectories[0].orientations.size(), 0);
  const std::string json = dse::viewSceneJson(scene);
  EXPECT_THAT(json, Not(HasSubstr("\"quat\"")));
  EXPECT_THAT(json, Not(HasSubstr("\"meshes\"")));
  EXPECT_THAT(json, HasSubstr(R"("notes":[["base",)"));

  // The search path finds the package: a folder of packages, or the package folder itself.
  for (const auto& folder : {dir / "packages", package}) {
    const dse::LinkMeshes found = dse::loadUrdfMeshes(urdf, chain, {{folder}});
    ASSERT_EQ(found.meshes.size(), 1u) << folder;
    EXPECT_EQ(std::filesystem::path(found.meshes[0].file), package / "meshes" / "tetra.stl");
  }
  // A file too large, by the option: a note.
  const dse::LinkMeshes small = dse::loadUrdfMeshes(urdf, chain, {{package}, 100});
  EXPECT_TRUE(small.meshes.empty());
  EXPECT_THAT(small.notes[1].text, HasSubstr("tetra.stl: 284 bytes, more than the 100 read"));
  // Relative paths and other schemes.
  writeFile(urdf, testRobot("http://example.com/tool.stl", "../packages/testbot/meshes/tetra.stl"));
  const dse::LinkMeshes relative = dse::loadUrdfMeshes(urdf, chain);
  ASSERT_EQ(relative.meshes.size(), 1u);
  EXPECT_EQ(relative.meshes[0].link, "upper");
  EXPECT_THAT(relative.notes.back().text, HasSubstr("a 'http://' URI: only package://, file:// and file paths"));
  // A malformed STL that is found is an error, naming the file.
  writeFile(package / "meshes" / "tetra.stl", "solid broken\nfacet normal 0 0 1\nouter loop\nvertex 0 0\n");
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::loadUrdfMeshes(urdf, chain); }),
              HasSubstr("tetra.stl: line 5: the file ends where 'a vertex coordinate' is expected"));
  // A chain that is not the URDF's.
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::loadUrdfMeshes(urdf, dse::fr3Chain<double>()); }),
              HasSubstr("no link 'fr3_link0'"));
  const std::string one_joint = R"(<robot name="r"><link name="base"/><link name="upper"/><link name="lower"/>
    <joint name="a" type="fixed"><parent link="base"/><child link="upper"/></joint>
    <joint name="b" type="revolute"><parent link="upper"/><child link="lower"/><axis xyz="0 1 0"/>
      <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>)";
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] {
                (void)dse::loadUrdfMeshes(urdf, dse::parseUrdfChain(one_joint, {"", "lower"}));
              }),
              HasSubstr("the chain base -> lower is not this URDF's"));
}

TEST(ViewMesh, ALargeMeshIsDecimatedToTheCapWithANote) {
  // A sphere of 2 * 120 * 60 = 14400 triangles.
  std::vector<Triangle> sphere;
  const auto at = [](int i, int j) {
    const double theta = std::numbers::pi * j / 60, phi = 2 * std::numbers::pi * i / 120;
    return Eigen::Vector3f(static_cast<float>(std::sin(theta) * std::cos(phi)),
                           static_cast<float>(std::sin(theta) * std::sin(phi)), static_cast<float>(std::cos(theta)));
  };
  for (int i = 0; i < 120; ++i)
    for (int j = 0; j < 60; ++j) {
      sphere.push_back({at(i, j), at(i, j + 1), at(i + 1, j + 1)});
      sphere.push_back({at(i, j), at(i + 1, j + 1), at(i + 1, j)});
    }
  const dse::TriangleMesh mesh = dse::parseStl(binaryStl(sphere));
  ASSERT_EQ(mesh.triangleCount(), 14400);
  const dse::TriangleMesh small = dse::decimateMesh(mesh, dse::kViewMeshMaxTriangles);
  EXPECT_LE(small.triangleCount(), dse::kViewMeshMaxTriangles);
  EXPECT_GT(small.triangleCount(), dse::kViewMeshMaxTriangles / 3);
  EXPECT_LT(small.triangles.maxCoeff(), static_cast<std::uint32_t>(small.vertexCount()));
  // Still the unit sphere: every vertex within a cell of it.
  for (dse::Index v = 0; v < small.vertexCount(); ++v) EXPECT_NEAR(small.vertices.col(v).norm(), 1.0, 0.05);
  EXPECT_EQ(dse::decimateMesh(mesh, 20000).triangles, mesh.triangles);  // under the cap: unchanged

  const auto chain = dse::parseUrdfChain(testRobot("t.stl"));
  dse::LinkMeshes meshes;
  meshes.meshes.push_back({"upper", 0, Eigen::Isometry3d::Identity(), Eigen::Vector3d::Ones(), "/x/ball.stl", mesh});
  const dse::ViewScene scene(chain, "ball", meshes);
  EXPECT_EQ(scene.meshes()[0].mesh.triangleCount(), small.triangleCount());
  ASSERT_EQ(scene.notes().size(), 1u);
  EXPECT_THAT(scene.notes()[0].text, HasSubstr("ball.stl: 14400 triangles, drawn decimated to "));

  meshes.meshes[0].frame = 5;
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] { dse::ViewScene bad(chain, "bad", meshes); }),
              HasSubstr("the mesh of link 'upper' moves with frame 5, the chain has frames -1 (the base) to 2"));
  meshes.meshes[0].frame = 0;
  meshes.meshes[0].mesh.triangles(1, 7) = 1u << 30;
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] { dse::ViewScene bad(chain, "bad", meshes); }),
              HasSubstr("a triangle's index 1073741824 is beyond its"));
}

}  // namespace
