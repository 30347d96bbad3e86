#pragma once
// The visual meshes of a URDF chain's links (target dse::urdf), for the viewer
// (dse/view/view_scene.hpp): every <visual><geometry><mesh filename="..." scale="..."/> of the
// links on the chain's path (the base link, every joint's child down to the tip), found, read and
// fixed to the chain frame the link moves with (dse/kinematics/link_meshes.hpp).
//
// Where a filename points:
//   package://pkg/rest  rest in the package folder pkg, looked for in the URDF's folder and each
//                       of its parents, then each folder of UrdfMeshOptions::search_path: in a
//                       folder named pkg itself (the URDF inside its package, pkg/urdf/robot.urdf)
//                       or in its subfolder pkg (a folder of packages)
//   file:///abs/path    that absolute path (%XX escapes decoded)
//   other/relative      relative to the URDF's folder; an absolute path as it is
// Only STL files are read (binary or ASCII, dse/urdf/stl_mesh.hpp). A visual that is not drawn as
// a mesh leaves a note naming its link and why instead (the viewer draws that link as a capsule):
// a file that is not found (naming where it was looked for), a format other than STL (.dae, .obj,
// ...), a URI scheme other than package:// and file://, a file larger than
// UrdfMeshOptions::max_file_bytes, a mesh of no triangles, a visual that is a box, cylinder or
// sphere. A file that is found but is not a well-formed STL is a dse::ParseError (stl_mesh.hpp),
// as is a non-finite <origin> or scale.

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <urdf_parser/urdf_parser.h>

#include <Eigen/Geometry>

#include "dse/error.hpp"
#include "dse/kinematics/link_meshes.hpp"
#include "dse/kinematics/serial_chain.hpp"
#include "dse/urdf/stl_mesh.hpp"
#include "dse/urdf/urdf_chain.hpp"

namespace dse {

struct UrdfMeshOptions {
  // Folders to look for package:// meshes in after the URDF's folder and its parents: folders of
  // packages, or package folders themselves.
  std::vector<std::filesystem::path> search_path;
  // A mesh file larger than this is not read (a note says so).
  std::uintmax_t max_file_bytes = std::uintmax_t{256} << 20;
};

namespace detail {

inline std::string lowerAscii(std::string_view text) {
  std::string out(text);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// `text` with its %XX escapes decoded (an incomplete escape is kept as it is).
inline std::string percentDecoded(std::string_view text) {
  const auto hex = [](char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  };
  std::string out;
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (text[i] == '%' && i + 2 < text.size() && hex(text[i + 1]) >= 0 && hex(text[i + 2]) >= 0) {
      out += static_cast<char>(16 * hex(text[i + 1]) + hex(text[i + 2]));
      i += 2;
    } else {
      out += text[i];
    }
  }
  return out;
}

inline bool isRegularFile(const std::filesystem::path& path) {
  std::error_code error;
  return std::filesystem::is_regular_file(path, error);
}

// The file a mesh filename of a URDF in `urdf_dir` names, or nullopt with `why` set.
inline std::optional<std::filesystem::path> resolveUrdfMeshFile(const std::string& uri,
                                                                const std::filesystem::path& urdf_dir,
                                                                const UrdfMeshOptions& options, std::string& why) {
  namespace fs = std::filesystem;
  const std::string scheme = lowerAscii(uri.substr(0, std::min(uri.find("://"), uri.size())));
  const fs::path dir = fs::absolute(urdf_dir).lexically_normal();
  if (uri.find("://") == std::string::npos) {
    const fs::path path = fs::path(uri).is_absolute() ? fs::path(uri) : dir / uri;
    if (isRegularFile(path)) return path;
    why = formatMessage("not found (", path.string(), ")");
    return std::nullopt;
  }
  const std::string rest = uri.substr(scheme.size() + 3);
  if (scheme == "file") {
    const std::string decoded = percentDecoded(rest);
    const fs::path path = fs::path(decoded).is_absolute() ? fs::path(decoded) : dir / decoded;
    if (isRegularFile(path)) return path;
    why = formatMessage("not found (", path.string(), ")");
    return std::nullopt;
  }
  if (scheme != "package") {
    why = formatMessage("a '", scheme, "://' URI: only package://, file:// and file paths are read");
    return std::nullopt;
  }
  const std::size_t slash = rest.find('/');
  if (slash == 0 || slash == std::string::npos || slash + 1 == rest.size()) {
    why = "not a package://<package>/<path> URI";
    return std::nullopt;
  }
  const std::string package = rest.substr(0, slash);
  const fs::path inside = fs::path(rest.substr(slash + 1));
  std::vector<fs::path> roots;
  for (fs::path p = dir;; p = p.parent_path()) {
    roots.push_back(p);
    if (p.parent_path() == p || p.parent_path().empty()) break;
  }
  std::string more;
  for (const fs::path& p : options.search_path) {
    roots.push_back(fs::absolute(p).lexically_normal());
    more += (more.empty() ? "" : ", ") + roots.back().string();
  }
  for (const fs::path& root : roots) {
    const fs::path trimmed = root.has_filename() ? root : root.parent_path();  // "a/b/" names b
    if (trimmed.filename() == package && isRegularFile(trimmed / inside)) return trimmed / inside;
    if (isRegularFile(root / package / inside)) return root / package / inside;
  }
  why = formatMessage("not found: no package folder '", package, "' holding ", inside.string(), " in or above ",
                      dir.string(),
                      more.empty() ? std::string(" (more folders: dse-view --mesh-path, UrdfMeshOptions::search_path)")
                                   : ", nor in " + more);
  return std::nullopt;
}

inline const char* meshFormatName(const std::string& extension) {
  if (extension == ".dae") return "COLLADA";
  if (extension == ".obj") return "Wavefront OBJ";
  if (extension == ".ply") return "PLY";
  if (extension == ".glb" || extension == ".gltf") return "glTF";
  return nullptr;
}

inline Eigen::Isometry3d urdfPose(const urdf::Pose& pose, std::string_view what) {
  const urdf::Rotation& r = pose.rotation;
  if (!finite3(pose.position) || !std::isfinite(r.x) || !std::isfinite(r.y) || !std::isfinite(r.z) ||
      !std::isfinite(r.w))
    throw ParseError(formatMessage(what, ": <origin> is not finite"));
  const Eigen::Quaterniond rotation(r.w, r.x, r.y, r.z);
  if (!(std::abs(rotation.norm() - 1.0) < 1e-9)) throw ParseError(formatMessage(what, ": <origin> is not a rotation"));
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = rotation.normalized().toRotationMatrix();
  out.translation() = Eigen::Vector3d(pose.position.x, pose.position.y, pose.position.z);
  return out;
}

inline const char* urdfGeometryName(int type) {
  switch (type) {
    case urdf::Geometry::BOX:
      return "box";
    case urdf::Geometry::CYLINDER:
      return "cylinder";
    case urdf::Geometry::SPHERE:
      return "sphere";
    default:
      return "mesh";
  }
}

// The meshes of `link`'s visuals, moving with `frame` at `frame_from_link`, added to `out`.
inline void addLinkMeshes(const urdf::Link& link, Index frame, const Eigen::Isometry3d& frame_from_link,
                          const std::filesystem::path& urdf_dir, const UrdfMeshOptions& options,
                          std::string_view source, LinkMeshes& out) {
  for (std::size_t v = 0; v < link.visual_array.size(); ++v) {
    const urdf::Visual* visual = link.visual_array[v].get();
    if (visual == nullptr || !visual->geometry) continue;
    const auto note = [&](auto&&... args) {
      out.notes.push_back({link.name, formatMessage("visual ", v, ": ", std::forward<decltype(args)>(args)...)});
    };
    const std::string what = formatMessage(source, ": link '", link.name, "', visual ", v);
    if (visual->geometry->type != urdf::Geometry::MESH) {
      note("a ", urdfGeometryName(visual->geometry->type), ", which the viewer does not draw");
      continue;
    }
    const auto& mesh = static_cast<const urdf::Mesh&>(*visual->geometry);
    const std::string extension = lowerAscii(std::filesystem::path(mesh.filename).extension().string());
    if (extension != ".stl") {
      const char* format = meshFormatName(extension);
      note(mesh.filename, " is ", format ? format : "not an STL file", format ? " (only STL meshes are read)" : "");
      continue;
    }
    std::string why;
    const std::optional<std::filesystem::path> file = resolveUrdfMeshFile(mesh.filename, urdf_dir, options, why);
    if (!file) {
      note(mesh.filename, ": ", why);
      continue;
    }
    std::error_code error;
    const std::uintmax_t bytes = std::filesystem::file_size(*file, error);
    if (!error && bytes > options.max_file_bytes) {
      note(mesh.filename, ": ", bytes, " bytes, more than the ", options.max_file_bytes,
           " read (UrdfMeshOptions::max_file_bytes)");
      continue;
    }
    if (!finite3(mesh.scale)) throw ParseError(formatMessage(what, ": <mesh scale> is not finite"));
    LinkMesh m;
    m.link = link.name;
    m.frame = frame;
    m.frame_from_mesh = frame_from_link * urdfPose(visual->origin, what);
    m.scale = Eigen::Vector3d(mesh.scale.x, mesh.scale.y, mesh.scale.z);
    m.file = file->string();
    m.mesh = readStl(*file);
    if (m.mesh.triangleCount() == 0) {
      note(mesh.filename, ": holds no triangles");
      continue;
    }
    out.meshes.push_back(std::move(m));
  }
}

}  // namespace detail

// The meshes of `chain`'s links in the URDF document `xml` of the folder `urdf_dir` (relative and
// package:// filenames are found from there): the path from the chain's base link to its tip
// link, which must be the chain's own (InvalidArgument otherwise). Errors: see above; the
// document's as parseUrdfChain.
[[nodiscard]] inline LinkMeshes parseUrdfMeshes(const std::string& xml, const std::filesystem::path& urdf_dir,
                                                const SerialChain<double>& chain, const UrdfMeshOptions& options = {},
                                                std::string_view source_name = "<string>") {
  const UrdfChainOptions chain_options{chain.baseLink(), chain.linkNames().back(), false};
  return detail::withUrdfPath(
      xml, chain_options, source_name,
      [&](const urdf::ModelInterface& model, const urdf::Link& base, const std::vector<const urdf::Joint*>& path) {
        LinkMeshes out;
        Index frame = -1;
        Eigen::Isometry3d frame_from_link = Eigen::Isometry3d::Identity();
        detail::addLinkMeshes(base, frame, frame_from_link, urdf_dir, options, source_name, out);
        for (const urdf::Joint* joint : path) {
          const JointSpec spec = detail::jointSpecFromUrdf(*joint, chain_options, source_name);
          if (spec.type == JointType::kFixed) {
            frame_from_link = frame_from_link * spec.parent_from_joint;
          } else {
            ++frame;
            frame_from_link.setIdentity();
            if (frame >= chain.dof() || chain.linkNames()[static_cast<std::size_t>(frame)] != spec.child_link)
              throw InvalidArgument(formatMessage("parseUrdfMeshes ", source_name, ": the chain ", chain.baseLink(),
                                                  " -> ", chain.linkNames().back(), " is not this URDF's"));
          }
          const urdf::LinkConstSharedPtr link = model.getLink(joint->child_link_name);
          if (link) detail::addLinkMeshes(*link, frame, frame_from_link, urdf_dir, options, source_name, out);
        }
        if (frame + 1 != chain.dof())
          throw InvalidArgument(formatMessage("parseUrdfMeshes ", source_name, ": the chain has ", chain.dof(),
                                              " movable joints, the URDF's path ", frame + 1));
        return out;
      });
}

// The meshes of `chain`'s links in the URDF file `path` (the file loadUrdfChain read the chain
// from). Errors: see above.
[[nodiscard]] inline LinkMeshes loadUrdfMeshes(const std::filesystem::path& path, const SerialChain<double>& chain,
                                               const UrdfMeshOptions& options = {}) {
  return parseUrdfMeshes(detail::readUrdfFile(path), std::filesystem::absolute(path).parent_path(), chain, options,
                         path.string());
}

}  // namespace dse
