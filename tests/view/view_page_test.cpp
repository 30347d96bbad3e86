// The viewer's scene, its JSON and its page (dse/view/): joint origins by forward kinematics, the
// page's data in its one place, strings that cannot end the page's script, and every bad input a
// typed error naming what was wrong. The page in a browser: tests/browser.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <string>

#include "dse/io/read_file.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/urdf/urdf_chain.hpp"
#include "dse/view/view_page.hpp"
#include "error_message.hpp"
#include "scratch_directory.hpp"

namespace {

using ::testing::HasSubstr;
using ::testing::Not;

// Two FR3 trajectories of 3 waypoints: the ready pose, then joint 1 turned by 0.1 and 0.2 rad.
dse::Batch<double> twoTrajectories() {
  dse::Batch<double> q(2, 3 * dse::kFr3Dof);
  for (dse::Index r = 0; r < 2; ++r)
    for (dse::Index k = 0; k < 3; ++k) {
      Eigen::VectorXd pose = dse::fr3ReadyPose();
      pose[0] += 0.1 * static_cast<double>(k) * static_cast<double>(r + 1);
      q.row(r).segment(k * dse::kFr3Dof, dse::kFr3Dof) = pose.transpose();
    }
  return q;
}

using dse_tests::messageOf;

TEST(ViewScene, PointsAreTheBaseOriginThenEveryFrameOriginAtEachWaypoint) {
  const auto chain = dse::fr3Chain<double>();
  dse::ViewScene scene(chain, "FR3");
  const dse::Batch<double> q = twoTrajectories();
  scene.addGroup("demos", q, {{"error", Eigen::Vector2d(1.5, 2.5)}});
  ASSERT_EQ(scene.pointsPerStep(), 9);
  EXPECT_EQ(scene.pointNames().front(), "fr3_link0");
  EXPECT_EQ(scene.pointNames().back(), "fr3_link8");
  EXPECT_EQ(scene.robot(), "fr3_link0 -> fr3_link8");
  ASSERT_EQ(scene.groups().size(), 1u);
  const dse::ViewTrajectory& t = scene.groups()[0].trajectories[1];
  EXPECT_EQ(t.label, "demos 1");
  EXPECT_EQ(t.steps, 3);
  ASSERT_EQ(t.points.cols(), 27);
  auto data = chain.makeData();
  for (dse::Index k = 0; k < 3; ++k) {
    const Eigen::VectorXd pose = q.row(1).segment(k * 7, 7).transpose();
    EXPECT_EQ(t.points.col(9 * k), Eigen::Vector3d::Zero());
    // The flange is the chain's tip; link1 sits 0.333 m above the base whatever the pose.
    EXPECT_LT((t.points.col(9 * k + 8) - chain.tipPose(data, pose).translation()).norm(), 1e-12);
    EXPECT_LT((t.points.col(9 * k + 1) - Eigen::Vector3d(0, 0, 0.333)).norm(), 1e-12);
  }
  // Joint 1 turns the arm about z: the flange's height stays, its heading turns by 0.4 rad over trajectory 1.
  const Eigen::Vector3d first = t.points.col(8), last = t.points.col(26);
  EXPECT_NEAR(first.z(), last.z(), 1e-12);
  EXPECT_NEAR(std::atan2(last.y(), last.x()) - std::atan2(first.y(), first.x()), 0.4, 1e-12);
  ASSERT_EQ(t.figures.size(), 1u);
  EXPECT_EQ(t.figures[0].first, "error");
  EXPECT_EQ(t.figures[0].second, 2.5);
}

TEST(ViewScene, AnyUrdfChainGivesItsOwnPoints) {
  const std::string urdf = R"(<robot name="r"><link name="b"/><link name="l1"/><link name="l2"/><link name="tip"/>
    <joint name="j1" type="revolute"><parent link="b"/><child link="l1"/><origin xyz="0 0 0.5"/><axis xyz="0 1 0"/>
      <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
    <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.25"/><axis xyz="0 0 1"/>
      <limit lower="0" upper="0.2" effort="1" velocity="1"/></joint>
    <joint name="f" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0 0 0.1"/></joint></robot>)";
  const auto chain = dse::parseUrdfChain(urdf, {}, "two.urdf");
  dse::ViewScene scene(chain, "two joints");
  dse::Batch<double> q(1, 4);
  q << 0.0, 0.0, 0.0, 0.2;  // upright, then the slide out by 0.2 m
  scene.addGroup("g", q);
  ASSERT_EQ(scene.pointsPerStep(), 4);  // b, l1, l2, tip
  const Eigen::Matrix3Xd& p = scene.groups()[0].trajectories[0].points;
  EXPECT_LT((p.col(3) - Eigen::Vector3d(0, 0, 0.85)).norm(), 1e-12);
  EXPECT_LT((p.col(7) - Eigen::Vector3d(0, 0, 1.05)).norm(), 1e-12);
}

TEST(ViewScene, BadGroupsAreTypedErrorsNamingWhatIsWrong) {
  const auto chain = dse::fr3Chain<double>();
  dse::ViewScene scene(chain, "FR3");
  const dse::Batch<double> q = twoTrajectories();
  scene.addGroup("demos", q);
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] { scene.addGroup("", q); }), HasSubstr("group name is empty"));
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] { scene.addGroup("demos", q); }),
              HasSubstr("'demos': the scene has a group of that name already"));
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] { scene.addGroup("none", q.topRows(0)); }),
              HasSubstr("'none': no trajectories"));
  EXPECT_THAT(messageOf<dse::DimensionMismatch>([&] { scene.addGroup("short", q.leftCols(20)); }),
              HasSubstr("'short': 20 columns are not whole waypoints of 7 joints"));
  dse::Batch<double> nan = q;
  nan(1, 7 * 2 + 3) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] { scene.addGroup("nan", nan); }),
              HasSubstr("'nan': trajectory 1, waypoint 2, joint 3 is nan"));
  EXPECT_THAT(messageOf<dse::DimensionMismatch>([&] {
                scene.addGroup("f", q, {{"err", Eigen::Vector3d::Ones()}});
              }),
              HasSubstr("'f': figure 'err' has 3 values for 2 trajectories"));
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] {
                scene.addGroup("f", q, {{"err", Eigen::Vector2d(1.0, std::numeric_limits<double>::infinity())}});
              }),
              HasSubstr("figure 'err' of trajectory 1 is inf"));
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] {
                scene.addGroup("f", q, {{"err", Eigen::Vector2d::Ones()}, {"err", Eigen::Vector2d::Ones()}});
              }),
              HasSubstr("figure 'err' is given twice"));
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] {
                scene.addGroup("f", q, {{"", Eigen::Vector2d::Ones()}});
              }),
              HasSubstr("figure 0 has no name"));
  EXPECT_EQ(scene.groups().size(), 1u);  // a rejected group leaves the scene as it was
}

TEST(ViewSceneJson, HoldsRoundedPointsAndStringsThatCannotEndTheScript) {
  const auto chain = dse::fr3Chain<double>();
  dse::ViewScene scene(chain, "a </script><b>title & \"quotes\"\n");
  scene.addGroup("rollouts <dse>", twoTrajectories(), {{"MMD-FK share", Eigen::Vector2d(-0.0125, 3e-7)}});
  const std::string json = dse::viewSceneJson(scene);
  EXPECT_THAT(json, HasSubstr(R"("title":"a \u003c/script\u003e\u003cb\u003etitle \u0026 \"quotes\"\n")"));
  EXPECT_THAT(json, Not(HasSubstr("</")));
  EXPECT_THAT(
      json,
      HasSubstr(
          R"({"name":"rollouts \u003cdse\u003e","trajectories":[{"label":"rollouts \u003cdse\u003e 0","steps":3,"xyz":[0,0,0,0,0,0.333,)"));
  EXPECT_THAT(json, HasSubstr(R"("figures":[["MMD-FK share",-0.0125]]})"));
  EXPECT_THAT(json, HasSubstr(R"("figures":[["MMD-FK share",3e-07]]})"));
  EXPECT_THAT(json, HasSubstr(R"("points":["fr3_link0","fr3_link1",)"));
  EXPECT_THAT(json, Not(HasSubstr("-0,")));
  EXPECT_THAT(json, HasSubstr(R"({"format":"dse-view","version":1,)"));
  // 0.1 mm: no coordinate has more than 4 decimals.
  const auto xyz = json.find("\"xyz\":[");
  const std::string numbers = json.substr(xyz, json.find(']', xyz) - xyz);
  EXPECT_THAT(numbers, Not(testing::ContainsRegex("\\.[0-9]{5}")));
  EXPECT_THAT(numbers, testing::ContainsRegex("\\.[0-9]{4}"));

  dse::ViewScene bad(chain, "\xff\xfe");
  bad.addGroup("g", twoTrajectories());
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] { (void)dse::viewSceneJson(bad); }),
              HasSubstr("the title \"\xff\xfe\" is not valid UTF-8"));
  dse::ViewScene accents(chain, "Gelenkwinkel \xc3\xa4 \xe2\x86\x92 \xf0\x9f\xa4\x96");  // ä → 🤖 pass as they are
  accents.addGroup("g", twoTrajectories());
  EXPECT_THAT(dse::viewSceneJson(accents), HasSubstr("Gelenkwinkel \xc3\xa4 \xe2\x86\x92 \xf0\x9f\xa4\x96"));
}

TEST(ViewPage, TheSceneGoesAtTheTemplatesOneMarkerAndThePageIsWrittenWhole) {
  const auto chain = dse::fr3Chain<double>();
  dse::ViewScene scene(chain, "FR3");
  scene.addGroup("demos", twoTrajectories());
  const std::string page = dse::renderViewPage("<p>before</p><script>@DSE_VIEW_DATA@</script>after", scene);
  EXPECT_EQ(page, "<p>before</p><script>" + dse::viewSceneJson(scene) + "</script>after");
  EXPECT_THAT(messageOf<dse::ParseError>([&] { (void)dse::renderViewPage("<html></html>", scene, "t.html"); }),
              HasSubstr("t.html: not a viewer page template, it has no @DSE_VIEW_DATA@"));
  EXPECT_THAT(
      messageOf<dse::ParseError>([&] { (void)dse::renderViewPage("@DSE_VIEW_DATA@ @DSE_VIEW_DATA@", scene, "t2"); }),
      HasSubstr("t2: holds @DSE_VIEW_DATA@ more than once"));

  const dse::test::ScratchDirectory dir;
  const auto page_template = dir.path() / "template.html";
  dse::writeFileAtomically(page_template, "<x>@DSE_VIEW_DATA@</x>");
  dse::writeViewPage(dir.path() / "view.html", scene, page_template);
  EXPECT_EQ(dse::readFile(dir.path() / "view.html"), "<x>" + dse::viewSceneJson(scene) + "</x>");
  EXPECT_THAT(
      messageOf<dse::IoError>([&] { dse::writeViewPage(dir.path() / "v.html", scene, dir.path() / "missing.html"); }),
      HasSubstr("missing.html"));
  EXPECT_THAT(messageOf<dse::IoError>([&] { dse::writeViewPage(dir.path() / "no" / "v.html", scene, page_template); }),
              HasSubstr("does not exist"));
  const dse::ViewScene empty(chain, "nothing");
  EXPECT_THAT(messageOf<dse::InvalidArgument>([&] { dse::writeViewPage(dir.path() / "v.html", empty, page_template); }),
              HasSubstr("the scene has no group to draw"));
  EXPECT_FALSE(std::filesystem::exists(dir.path() / "v.html"));
}

#ifdef DSE_VIEW_TEMPLATE_BUILT
// The build tree's template: three.js inline, the data marker once, no script loaded from elsewhere.
TEST(ViewPage, TheBundledTemplateIsFoundAndSelfContained) {
  const std::filesystem::path path = dse::viewTemplatePath();
  EXPECT_EQ(path.filename(), "view_template.html");
  const std::string text = dse::readFile(path);
  EXPECT_GT(text.size(), 200000u);  // three.js is in it
  EXPECT_THAT(text, HasSubstr("three.js 0.180.0"));
  EXPECT_THAT(text, Not(HasSubstr("<script src")));
  EXPECT_THAT(text, Not(HasSubstr(" import(")));
  const dse::ViewScene scene = [] {
    dse::ViewScene s(dse::fr3Chain<double>(), "FR3");
    s.addGroup("demos", twoTrajectories());
    return s;
  }();
  const std::string page = dse::renderViewPage(text, scene);
  EXPECT_THAT(page, Not(HasSubstr("@DSE_VIEW_DATA@")));
  EXPECT_THAT(page, HasSubstr(R"(<script id="dse-view-data" type="application/json">{"format":"dse-view")"));
}
#endif

}  // namespace
