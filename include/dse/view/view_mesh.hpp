#pragma once
// How big a link mesh the viewer's page holds (dse/view/view_scene.hpp): at most
// kViewMeshMaxTriangles triangles a mesh. A larger one is decimated by vertex clustering: its
// vertices are merged per cell of a grid over its bounding box (each cell's vertex the mean of its
// vertices), triangles whose corners fall in fewer than three cells and repeated triangles are
// dropped, on the finest grid (cells per side of the box's longest side, found by bisection up to
// 4096) that leaves at most the cap. Coarse, but fast and enough for a picture of the arm; the
// scene notes each decimated mesh.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/kinematics/link_meshes.hpp"

namespace dse {

// 10000 triangles: the page holds a mesh of V vertices and T triangles as 12 V + 6 T bytes
// (float32 coordinates, uint16 indices) in base64, about 0.15 MB for a mesh at the cap.
inline constexpr Index kViewMeshMaxTriangles = 10000;

namespace detail {

struct TriangleKeyHash {
  std::size_t operator()(const std::array<std::uint32_t, 3>& k) const {
    std::uint64_t h = 0x9E3779B97F4A7C15ull;
    for (const std::uint32_t x : k) h = (h ^ x) * 0xBF58476D1CE4E5B9ull;
    return static_cast<std::size_t>(h ^ (h >> 31));
  }
};

// `mesh` with its vertices clustered on a grid of `cells` cells along the longest side of the
// box [low, low + extent].
inline TriangleMesh clusterVertices(const TriangleMesh& mesh, const Eigen::Vector3f& low, float extent, int cells) {
  const float cell = extent / static_cast<float>(cells);
  std::unordered_map<std::uint64_t, std::uint32_t> cluster_of_cell;
  std::vector<std::uint32_t> cluster(static_cast<std::size_t>(mesh.vertexCount()));
  std::vector<Eigen::Vector3d> sums;
  std::vector<double> counts;
  for (Index v = 0; v < mesh.vertexCount(); ++v) {
    std::uint64_t key = 0;
    for (int c = 0; c < 3; ++c) {
      float at = std::floor((mesh.vertices(c, v) - low[c]) / cell);
      if (!(at > 0.0f)) at = 0.0f;  // nan too (0 / 0 when the cell underflows)
      at = std::min(at, static_cast<float>(cells - 1));
      const auto index = static_cast<std::uint64_t>(at);
      key = key * static_cast<std::uint64_t>(cells) + index;
    }
    const auto [it, added] = cluster_of_cell.try_emplace(key, static_cast<std::uint32_t>(sums.size()));
    if (added) {
      sums.emplace_back(Eigen::Vector3d::Zero());
      counts.push_back(0.0);
    }
    cluster[static_cast<std::size_t>(v)] = it->second;
    sums[it->second] += mesh.vertices.col(v).cast<double>();
    counts[it->second] += 1.0;
  }
  std::unordered_set<std::array<std::uint32_t, 3>, TriangleKeyHash> seen;
  std::vector<std::uint32_t> kept;
  constexpr std::uint32_t kUnused = 0xFFFFFFFFu;
  std::vector<std::uint32_t> compact(sums.size(), kUnused);
  std::vector<std::uint32_t> order;  // cluster of each output vertex
  for (Index t = 0; t < mesh.triangleCount(); ++t) {
    std::array<std::uint32_t, 3> corners{};
    for (int c = 0; c < 3; ++c) corners[c] = cluster[mesh.triangles(c, t)];
    if (corners[0] == corners[1] || corners[1] == corners[2] || corners[0] == corners[2]) continue;
    std::array<std::uint32_t, 3> sorted = corners;
    std::sort(sorted.begin(), sorted.end());
    if (!seen.insert(sorted).second) continue;
    for (const std::uint32_t k : corners) {
      if (compact[k] == kUnused) {
        compact[k] = static_cast<std::uint32_t>(order.size());
        order.push_back(k);
      }
      kept.push_back(compact[k]);
    }
  }
  TriangleMesh out;
  out.vertices.resize(3, static_cast<Index>(order.size()));
  for (std::size_t i = 0; i < order.size(); ++i)
    out.vertices.col(static_cast<Index>(i)) = (sums[order[i]] / counts[order[i]]).cast<float>();
  out.triangles = Eigen::Map<const Eigen::Matrix<std::uint32_t, 3, Eigen::Dynamic>>(
      kept.data(), 3, static_cast<Index>(kept.size() / 3));
  return out;
}

}  // namespace detail

// `mesh` when it has at most `max_triangles` triangles, else decimated to at most that many (see
// above). `mesh`'s triangle indices must be below its vertex count.
[[nodiscard]] inline TriangleMesh decimateMesh(const TriangleMesh& mesh, Index max_triangles = kViewMeshMaxTriangles) {
  if (mesh.triangleCount() <= max_triangles) return mesh;
  const Eigen::Vector3f low = mesh.vertices.rowwise().minCoeff(), high = mesh.vertices.rowwise().maxCoeff();
  const float extent = (high - low).maxCoeff() * (1.0f + 1e-6f);
  if (!(extent > 0.0f) || !std::isfinite(extent)) return detail::clusterVertices(mesh, low, 1.0f, 1);  // one point
  int valid = 1, invalid = 4097;  // one cell leaves no triangle
  while (invalid - valid > 1) {
    const int cells = valid + (invalid - valid) / 2;
    if (detail::clusterVertices(mesh, low, extent, cells).triangleCount() <= max_triangles)
      valid = cells;
    else
      invalid = cells;
  }
  return detail::clusterVertices(mesh, low, extent, valid);
}

}  // namespace dse
