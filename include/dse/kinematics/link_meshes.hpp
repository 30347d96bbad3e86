#pragma once
// What a serial chain's links look like: triangle meshes fixed to the chain's frames, as a robot
// description names them (the URDF's <visual><geometry><mesh>: dse/urdf/urdf_meshes.hpp finds and
// reads them), for drawing (dse/view/view_scene.hpp). Plain data, no file formats.
//
// A mesh moves with one frame of its SerialChain (dse/kinematics/serial_chain.hpp): frame -1 is
// the base link, frame i the child link of movable joint i. A link fixed below such a frame (by
// fixed joints) moves with it at a constant offset, so every link of the chain's path maps to one
// frame and one constant transform:
//   base_from_vertex = base_from_frame(frame) * frame_from_mesh * Scale(scale) * vertex.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "dse/batch.hpp"

namespace dse {

// An indexed triangle mesh: vertices in the mesh file's units, triangles of three vertex indices
// each (counter-clockwise seen from outside, as STL orders them).
struct TriangleMesh {
  Eigen::Matrix3Xf vertices;
  Eigen::Matrix<std::uint32_t, 3, Eigen::Dynamic> triangles;

  [[nodiscard]] Index vertexCount() const { return vertices.cols(); }
  [[nodiscard]] Index triangleCount() const { return triangles.cols(); }
};

// One visual mesh of one link of a chain.
struct LinkMesh {
  std::string link;  // the robot description's link
  Index frame = -1;  // the chain frame it moves with: -1 the base, i the child of movable joint i
  Eigen::Isometry3d frame_from_mesh = Eigen::Isometry3d::Identity();  // fixed joints, then the visual's origin
  Eigen::Vector3d scale = Eigen::Vector3d::Ones();                    // applied to the vertices first
  std::string file;                                                   // where the mesh was read from
  TriangleMesh mesh;
};

// Something a reader of link meshes tells about a link it does not draw as a mesh (a file that is
// not found or not of a supported format, a visual that is no mesh, ...): the viewer draws that
// link as a capsule and shows the note.
struct LinkMeshNote {
  std::string link;
  std::string text;
};

struct LinkMeshes {
  std::vector<LinkMesh> meshes;
  std::vector<LinkMeshNote> notes;

  [[nodiscard]] bool empty() const { return meshes.empty() && notes.empty(); }
};

}  // namespace dse
