#pragma once
// What dse's 3-D viewer draws (dse/view/view_page.hpp writes it as one HTML page): a robot's joint
// origins at every waypoint of named groups of trajectories (the demos, each method's rollouts, a
// reference, ...), each trajectory with the figures its caller gives (its MMD-FK contribution, its
// path error, ...), which the page shows on hover.
//
// The points of a waypoint are the chain's base origin and then the origin of every frame of the
// SerialChain (the child link of each movable joint, then the tip), posed by forward kinematics
// here, so the page needs no kinematics of its own: it draws a link between successive points and
// the flange path through the last one.
//
// Meshes. A scene made with the links' meshes (dse/kinematics/link_meshes.hpp; from a URDF:
// dse/urdf/urdf_meshes.hpp) holds them, each decimated to at most kViewMeshMaxTriangles
// (dse/view/view_mesh.hpp), and keeps the orientation of every point a mesh moves with (the posed
// points) at each waypoint, so that the page draws those links as their meshes and the others as
// capsules. Without meshes no orientation is kept and the page is as before. The meshes' notes
// (links not drawn as meshes, and why) and the scene's own (a decimated mesh) go to the page too.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/link_meshes.hpp"
#include "dse/kinematics/serial_chain.hpp"
#include "dse/view/view_mesh.hpp"

namespace dse {

// One value per trajectory of a group, shown under `name` (e.g. "path error [mm]").
struct ViewFigure {
  std::string name;
  Eigen::VectorXd values;
};

struct ViewTrajectory {
  std::string label;
  Index steps = 0;
  Eigen::Matrix3Xd points;  // 3 x (steps * points per waypoint), waypoint-major, metres in the base frame
  // 4 x (steps * posed points), waypoint-major: the base_from_point rotation of each posed point
  // (ViewScene::posedPoints) as a unit quaternion x, y, z, w with w >= 0. Empty without meshes.
  Eigen::Matrix4Xd orientations;
  std::vector<std::pair<std::string, double>> figures;
};

struct ViewGroup {
  std::string name;
  std::vector<ViewTrajectory> trajectories;
};

class ViewScene {
 public:
  // An empty scene of `chain`'s robot, titled `title` on the page, its links drawn as `meshes`
  // where it has some (a mesh over kViewMeshMaxTriangles is decimated, with a note) and as
  // capsules elsewhere. InvalidArgument naming the link for a mesh of a frame the chain does not
  // have, of no triangles, a triangle index beyond its vertices, or a non-finite vertex, scale or
  // transform.
  ViewScene(const SerialChain<double>& chain, std::string title, LinkMeshes meshes = {})
      : chain_(chain), title_(std::move(title)), notes_(std::move(meshes.notes)) {
    point_names_.push_back(chain_.baseLink());
    for (const std::string& link : chain_.linkNames()) point_names_.push_back(link);
    for (LinkMesh& m : meshes.meshes) {
      const std::string who = formatMessage("ViewScene: the mesh of link '", m.link, "'");
      if (m.frame < -1 || m.frame > chain_.dof())
        throw InvalidArgument(formatMessage(who, " moves with frame ", m.frame,
                                            ", the chain has frames -1 (the base) to ", chain_.dof()));
      if (m.mesh.triangleCount() == 0) throw InvalidArgument(formatMessage(who, " has no triangles"));
      if (!m.mesh.vertices.allFinite()) throw InvalidArgument(formatMessage(who, " has a vertex that is not finite"));
      if (m.mesh.triangles.maxCoeff() >= static_cast<std::uint32_t>(m.mesh.vertexCount()))
        throw InvalidArgument(formatMessage(who, ": a triangle's index ", m.mesh.triangles.maxCoeff(),
                                            " is beyond its ", m.mesh.vertexCount(), " vertices"));
      if (!m.scale.allFinite() || !m.frame_from_mesh.matrix().allFinite())
        throw InvalidArgument(formatMessage(who, ": its scale or transform is not finite"));
      if (m.mesh.triangleCount() > kViewMeshMaxTriangles) {
        const Index before = m.mesh.triangleCount();
        m.mesh = decimateMesh(m.mesh, kViewMeshMaxTriangles);
        notes_.push_back({m.link, formatMessage(std::filesystem::path(m.file).filename().string(), ": ", before,
                                                " triangles, drawn decimated to ", m.mesh.triangleCount(),
                                                " (the viewer's cap: ", kViewMeshMaxTriangles, " a mesh)")});
        if (m.mesh.triangleCount() == 0) continue;
      }
      posed_points_.push_back(m.frame + 1);
      meshes_.push_back(std::move(m));
    }
    std::sort(posed_points_.begin(), posed_points_.end());
    posed_points_.erase(std::unique(posed_points_.begin(), posed_points_.end()), posed_points_.end());
  }

  // Adds the group `name` of trajectories (count x horizon * dof joint positions, one trajectory a
  // row, waypoint-major: dse/batch.hpp), labelled "<name> <row>", with `figures`, one value per
  // row each. Throws InvalidArgument for an empty or repeated group name, no rows, a non-finite
  // joint value or figure value (naming the group, row, waypoint and joint or figure), an empty or
  // repeated figure name; DimensionMismatch for columns that are not whole waypoints of the
  // chain's joints, or a figure whose size is not the number of rows.
  void addGroup(std::string name, ConstBatchRef<double> trajectories, const std::vector<ViewFigure>& figures = {}) {
    const std::string who = formatMessage("ViewScene::addGroup '", name, "'");
    if (name.empty()) throw InvalidArgument("ViewScene::addGroup: the group name is empty");
    for (const ViewGroup& g : groups_)
      if (g.name == name) throw InvalidArgument(formatMessage(who, ": the scene has a group of that name already"));
    const Index dof = chain_.dof();
    if (trajectories.rows() < 1) throw InvalidArgument(formatMessage(who, ": no trajectories"));
    if (trajectories.cols() < dof || trajectories.cols() % dof != 0)
      throw DimensionMismatch(
          formatMessage(who, ": ", trajectories.cols(), " columns are not whole waypoints of ", dof, " joints"));
    for (std::size_t f = 0; f < figures.size(); ++f) {
      const ViewFigure& figure = figures[f];
      if (figure.name.empty()) throw InvalidArgument(formatMessage(who, ": figure ", f, " has no name"));
      for (std::size_t e = 0; e < f; ++e)
        if (figures[e].name == figure.name)
          throw InvalidArgument(formatMessage(who, ": figure '", figure.name, "' is given twice"));
      if (figure.values.size() != trajectories.rows())
        throw DimensionMismatch(formatMessage(who, ": figure '", figure.name, "' has ", figure.values.size(),
                                              " values for ", trajectories.rows(), " trajectories"));
      for (Index r = 0; r < figure.values.size(); ++r)
        if (!std::isfinite(figure.values[r]))
          throw InvalidArgument(
              formatMessage(who, ": figure '", figure.name, "' of trajectory ", r, " is ", figure.values[r]));
    }
    const Index steps = trajectories.cols() / dof, points = pointsPerStep();
    const auto posed = static_cast<Index>(posed_points_.size());
    ViewGroup group{std::move(name), {}};
    auto data = chain_.makeData();
    for (Index r = 0; r < trajectories.rows(); ++r) {
      ViewTrajectory t{formatMessage(group.name, " ", r),
                       steps,
                       Eigen::Matrix3Xd(3, steps * points),
                       Eigen::Matrix4Xd(4, steps * posed),
                       {}};
      for (Index k = 0; k < steps; ++k) {
        const auto q = trajectories.row(r).segment(k * dof, dof).transpose();
        for (Index j = 0; j < dof; ++j)
          if (!std::isfinite(q[j]))
            throw InvalidArgument(
                formatMessage(who, ": trajectory ", r, ", waypoint ", k, ", joint ", j, " is ", q[j]));
        chain_.forwardKinematics(data, q);
        t.points.col(k * points).setZero();  // the base origin
        t.points.middleCols(k * points + 1, points - 1) = data.frame_position;
        for (Index i = 0; i < posed; ++i) {
          const Index p = posed_points_[static_cast<std::size_t>(i)];
          Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // the base's
          if (p > 0) rotation = Eigen::Quaterniond(data.frame_rotation[static_cast<std::size_t>(p - 1)]).normalized();
          if (rotation.w() < 0.0) rotation.coeffs() = -rotation.coeffs();
          t.orientations.col(k * posed + i) = rotation.coeffs();  // Eigen's coeffs are x, y, z, w
        }
      }
      for (const ViewFigure& figure : figures) t.figures.emplace_back(figure.name, figure.values[r]);
      group.trajectories.push_back(std::move(t));
    }
    groups_.push_back(std::move(group));
  }

  [[nodiscard]] const std::string& title() const { return title_; }
  // "<base link> -> <tip link>".
  [[nodiscard]] std::string robot() const { return chain_.baseLink() + " -> " + chain_.linkNames().back(); }
  // The base link, then the link of every frame: dof + 2 names, one per point of a waypoint.
  [[nodiscard]] const std::vector<std::string>& pointNames() const { return point_names_; }
  [[nodiscard]] Index pointsPerStep() const { return static_cast<Index>(point_names_.size()); }
  [[nodiscard]] const std::vector<ViewGroup>& groups() const { return groups_; }
  [[nodiscard]] const SerialChain<double>& chain() const { return chain_; }
  // The meshes drawn (decimated where they were over the cap); a mesh of frame f moves with point f + 1.
  [[nodiscard]] const std::vector<LinkMesh>& meshes() const { return meshes_; }
  // The points whose orientations the trajectories keep: those the meshes move with, ascending.
  [[nodiscard]] const std::vector<Index>& posedPoints() const { return posed_points_; }
  // Links not drawn as meshes and why, and meshes drawn decimated.
  [[nodiscard]] const std::vector<LinkMeshNote>& notes() const { return notes_; }

 private:
  SerialChain<double> chain_;
  std::string title_;
  std::vector<std::string> point_names_;
  std::vector<LinkMesh> meshes_;
  std::vector<Index> posed_points_;
  std::vector<LinkMeshNote> notes_;
  std::vector<ViewGroup> groups_;
};

}  // namespace dse
