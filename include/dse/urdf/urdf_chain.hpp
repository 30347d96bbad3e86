#pragma once
// Serial chains from URDF (target dse::urdf: urdfdom + console_bridge).
//
// The chain runs from a base link down the kinematic tree to a tip link; joints off that path are
// ignored. URDF origins map to parent_from_joint = Trans(xyz) * Rz(yaw) Ry(pitch) Rx(roll) (urdfdom
// gives the rotation as a quaternion, which is used as is); axes are normalised.
//
// Errors: every failure is a dse::ParseError whose message names the source (file path or the
// given source name) and the element: XML or URDF that urdfdom rejects (its console_bridge
// messages are captured into the exception, never printed), an unreadable file, a base or tip link
// that does not exist or is not above / below the other, a branching tree with no tip given, a
// floating or planar joint on the path, a zero or non-finite axis, non-finite origins or origins
// beyond 1e9 m, a cycle of joints or a link with two parent joints on the way, elements nested more
// than 256 deep (which would overflow the XML parser's stack), limits with
// lower > upper or a negative velocity, and (when UrdfChainOptions::require_limits) a revolute or
// prismatic joint without a position range or velocity limit.
//
// Thread-safety: urdfdom logs through console_bridge's process-wide handler, so parses are
// serialised by a mutex; while one runs, console_bridge messages of other threads are captured
// into it.

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <mutex>
#include <string>
#include <string_view>
#include <type_traits>
#include <unordered_set>
#include <vector>

#include <console_bridge/console.h>
#include <tinyxml.h>
#include <urdf_parser/urdf_parser.h>

#include <Eigen/Geometry>

#include "dse/error.hpp"
#include "dse/kinematics/joint_spec.hpp"
#include "dse/kinematics/serial_chain.hpp"

namespace dse {

struct UrdfChainOptions {
  std::string base_link;  // empty: the root link of the tree
  std::string tip_link;   // empty: the single leaf below base_link (an error if the tree branches)
  // Revolute and prismatic joints must state a position range (lower < upper) and a velocity limit
  // (> 0). When false, a joint whose <limit> omits lower/upper (urdfdom reads both as 0) is
  // unbounded and velocity="0" means no velocity limit.
  bool require_limits = true;
};

namespace detail {

// console_bridge output handler that collects urdfdom's messages while a parse runs. It is never
// destroyed, so console_bridge's "previous handler" pointer to it stays valid; outside a parse it
// prints like console_bridge's default handler.
class UrdfdomLog final : public console_bridge::OutputHandler {
 public:
  static UrdfdomLog& instance() {
    static auto* log = new UrdfdomLog;  // intentionally leaked, see above
    return *log;
  }

  void log(const std::string& text, console_bridge::LogLevel level, const char* filename, int line) override {
    if (!capturing_) {
      fallback_.log(text, level, filename, line);
      return;
    }
    if (level < console_bridge::CONSOLE_BRIDGE_LOG_WARN) return;
    if (!text_.empty()) text_ += "; ";
    text_ += text;
  }

  // Routes console_bridge to this handler until the returned guard is destroyed.
  class Capture {
   public:
    Capture() : lock_(mutex()), previous_level_(console_bridge::getLogLevel()) {
      instance().text_.clear();
      instance().capturing_ = true;
      console_bridge::setLogLevel(console_bridge::CONSOLE_BRIDGE_LOG_WARN);
      console_bridge::useOutputHandler(&instance());
    }
    ~Capture() {
      console_bridge::restorePreviousOutputHandler();
      console_bridge::setLogLevel(previous_level_);
      instance().capturing_ = false;
    }
    Capture(const Capture&) = delete;
    Capture& operator=(const Capture&) = delete;

    [[nodiscard]] const std::string& text() const { return instance().text_; }

   private:
    static std::mutex& mutex() {
      static std::mutex m;
      return m;
    }
    std::lock_guard<std::mutex> lock_;
    console_bridge::LogLevel previous_level_;
  };

 private:
  UrdfdomLog() = default;
  console_bridge::OutputHandlerSTD fallback_;
  std::string text_;
  bool capturing_ = false;
};

inline bool finite3(const urdf::Vector3& v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }

inline const char* urdfJointTypeName(int type) {
  switch (type) {
    case urdf::Joint::REVOLUTE:
      return "revolute";
    case urdf::Joint::CONTINUOUS:
      return "continuous";
    case urdf::Joint::PRISMATIC:
      return "prismatic";
    case urdf::Joint::FLOATING:
      return "floating";
    case urdf::Joint::PLANAR:
      return "planar";
    case urdf::Joint::FIXED:
      return "fixed";
    default:
      return "unknown";
  }
}

// The leaves below `root`, depth first without recursion (a long chain cannot exhaust the stack).
// urdfdom gives a link the parent of its last joint as child and keeps it as a child of every
// parent, so a link with two parents can close a cycle below the root: that is a ParseError.
inline std::vector<std::string> collectLeaves(const urdf::Link& root, std::string_view source) {
  std::vector<std::string> leaves;
  std::vector<const urdf::Link*> stack{&root};
  std::unordered_set<const urdf::Link*> visited;
  while (!stack.empty()) {
    const urdf::Link* link = stack.back();
    stack.pop_back();
    if (!visited.insert(link).second)
      throw ParseError(formatMessage(source, ": link '", link->name, "' is reached twice below link '", root.name,
                                     "': a link with two parent joints, or a cycle"));
    if (link->child_links.empty()) leaves.push_back(link->name);
    for (auto it = link->child_links.rbegin(); it != link->child_links.rend(); ++it) stack.push_back(it->get());
  }
  return leaves;
}

// urdfdom's links own their children through shared_ptr, so the cycle of links urdfdom accepts
// when it does not hold the root would never be freed. Clears every link's children when it goes
// out of scope, so the model is freed whatever its shape.
class UrdfModelGuard {
 public:
  explicit UrdfModelGuard(urdf::ModelInterfaceSharedPtr model) : model_(std::move(model)) {}
  ~UrdfModelGuard() {
    if (!model_) return;
    for (auto& entry : model_->links_) {
      entry.second->child_links.clear();
      entry.second->child_joints.clear();
    }
  }
  UrdfModelGuard(const UrdfModelGuard&) = delete;
  UrdfModelGuard& operator=(const UrdfModelGuard&) = delete;

 private:
  urdf::ModelInterfaceSharedPtr model_;
};

// TinyXML, urdfdom's XML parser, parses and frees nested elements recursively, so a deep enough
// nesting overflows the stack; no URDF nests more than a few levels. The deepest nesting of `xml`,
// counted over start and end tags the way TinyXML reads them (comments, CDATA, declarations and
// quoted attribute values skipped; an end tag closes one level whatever its name).
inline constexpr std::size_t kMaxUrdfNesting = 256;
inline std::size_t xmlNestingDepth(std::string_view xml) {
  std::size_t depth = 0, deepest = 0;
  std::size_t i = xml.find('<');
  const auto skipPast = [&](std::string_view end) {
    const std::size_t at = xml.find(end, i + 1);
    i = at == std::string_view::npos ? xml.size() : at + end.size();
  };
  while (i < xml.size()) {
    const std::string_view rest = xml.substr(i);
    if (rest.starts_with("<!--")) {
      skipPast("-->");
    } else if (rest.starts_with("<![CDATA[")) {
      skipPast("]]>");
    } else if (rest.starts_with("<?")) {
      skipPast("?>");
    } else if (rest.starts_with("<!")) {
      skipPast(">");
    } else if (rest.starts_with("</")) {
      depth -= depth > 0;
      skipPast(">");
    } else {  // a start tag, to its '>'; a quote opens a value only after '='
      std::size_t j = i + 1;
      bool after_equals = false;
      for (; j < xml.size() && xml[j] != '>'; ++j) {
        const char c = xml[j];
        if (after_equals && (c == '"' || c == '\'')) {
          const std::size_t close = xml.find(c, j + 1);
          j = close == std::string_view::npos ? xml.size() - 1 : close;
          after_equals = false;
        } else if (c == '=') {
          after_equals = true;
        } else if (c != ' ' && c != '\t' && c != '\n' && c != '\r') {
          after_equals = false;
        }
      }
      if (!(j < xml.size() && xml[j - 1] == '/')) deepest = std::max(deepest, ++depth);
      i = j + 1;
    }
    i = std::min(xml.find('<', std::min(i, xml.size())), xml.size());
  }
  return deepest;
}

// urdfdom links every joint's parent to its child (through shared_ptr) before it checks the tree,
// so a cycle of joints leaks its links when it then rejects the file, or shows a cycle to the walks
// below when it does not. The parent -> child edges, read as urdfdom reads them (with the same
// TinyXML), are checked for a cycle first; malformed XML is left to urdfdom to report.
inline void rejectJointCycles(const std::string& xml, std::string_view source) {
  TiXmlDocument doc;
  doc.Parse(xml.c_str());
  const TiXmlElement* robot = doc.Error() ? nullptr : doc.FirstChildElement("robot");
  if (robot == nullptr) return;
  std::map<std::string, std::vector<std::string>, std::less<>> children;
  for (const TiXmlElement* joint = robot->FirstChildElement("joint"); joint;
       joint = joint->NextSiblingElement("joint")) {
    const TiXmlElement* parent = joint->FirstChildElement("parent");
    const TiXmlElement* child = joint->FirstChildElement("child");
    const char* parent_link = parent ? parent->Attribute("link") : nullptr;
    const char* child_link = child ? child->Attribute("link") : nullptr;
    if (parent_link && child_link) children[parent_link].emplace_back(child_link);
  }
  // Depth first from every link, without recursion: 1 = on the current path, 2 = done.
  std::map<std::string_view, int, std::less<>> state;
  for (const auto& entry : children) {
    if (state[entry.first] != 0) continue;
    std::vector<std::pair<std::string_view, std::size_t>> path{{entry.first, 0}};
    state[entry.first] = 1;
    while (!path.empty()) {
      const std::string_view link = path.back().first;
      const auto it = children.find(link);
      if (it == children.end() || path.back().second == it->second.size()) {
        state[link] = 2;
        path.pop_back();
        continue;
      }
      const std::string_view child = it->second[path.back().second++];
      int& seen = state[child];
      if (seen == 1)
        throw ParseError(formatMessage(source, ": the joints form a cycle: link '", child,
                                       "' is its own ancestor (through '", link, "')"));
      if (seen == 0) {
        seen = 1;
        path.emplace_back(child, 0);
      }
    }
  }
}

// Origins beyond this many metres are rejected: chained, they would overflow the link positions.
inline constexpr double kMaxUrdfOriginMetres = 1e9;

inline JointSpec jointSpecFromUrdf(const urdf::Joint& joint, const UrdfChainOptions& options, std::string_view source) {
  const auto fail = [&](auto&&... args) {
    return ParseError(formatMessage(source, ": joint '", joint.name, "': ", std::forward<decltype(args)>(args)...));
  };
  JointSpec spec;
  spec.name = joint.name;
  spec.child_link = joint.child_link_name;
  switch (joint.type) {
    case urdf::Joint::REVOLUTE:
      spec.type = JointType::kRevolute;
      break;
    case urdf::Joint::CONTINUOUS:
      spec.type = JointType::kContinuous;
      break;
    case urdf::Joint::PRISMATIC:
      spec.type = JointType::kPrismatic;
      break;
    case urdf::Joint::FIXED:
      spec.type = JointType::kFixed;
      break;
    default:
      throw fail("type ", urdfJointTypeName(joint.type),
                 " is not supported on a serial chain (revolute, continuous, prismatic, fixed)");
  }

  const urdf::Pose& origin = joint.parent_to_joint_origin_transform;
  const urdf::Rotation& r = origin.rotation;
  if (!finite3(origin.position) || !std::isfinite(r.x) || !std::isfinite(r.y) || !std::isfinite(r.z) ||
      !std::isfinite(r.w))
    throw fail("<origin> is not finite");
  const urdf::Vector3& xyz = origin.position;
  if (std::max({std::abs(xyz.x), std::abs(xyz.y), std::abs(xyz.z)}) > kMaxUrdfOriginMetres)
    throw fail("<origin xyz=\"", xyz.x, " ", xyz.y, " ", xyz.z, "\"> is beyond ", kMaxUrdfOriginMetres, " m");
  Eigen::Quaterniond rotation(r.w, r.x, r.y, r.z);  // Eigen is w-first, urdf::Rotation x, y, z, w
  if (!(std::abs(rotation.norm() - 1.0) < 1e-9)) throw fail("<origin> rotation is not a unit quaternion");
  spec.parent_from_joint = Eigen::Isometry3d::Identity();
  spec.parent_from_joint.linear() = rotation.normalized().toRotationMatrix();
  spec.parent_from_joint.translation() = Eigen::Vector3d(origin.position.x, origin.position.y, origin.position.z);
  if (spec.type == JointType::kFixed) return spec;

  if (!finite3(joint.axis)) throw fail("<axis> is not finite");
  spec.axis = Eigen::Vector3d(joint.axis.x, joint.axis.y, joint.axis.z);
  if (!(spec.axis.norm() > 1e-12)) throw fail("<axis xyz=\"", spec.axis.transpose(), "\"> has zero length");

  const urdf::JointLimits* limits = joint.limits.get();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  if (limits != nullptr) {
    if (!std::isfinite(limits->lower) || !std::isfinite(limits->upper) || std::isnan(limits->velocity))
      throw fail("<limit> is not finite");
    if (limits->velocity < 0.0) throw fail("<limit velocity=\"", limits->velocity, "\"> is negative");
    spec.velocity = limits->velocity > 0.0 ? limits->velocity : kInf;
  }
  const bool needs_range = spec.type == JointType::kRevolute || spec.type == JointType::kPrismatic;
  if (!needs_range) return spec;
  if (limits == nullptr) throw fail("no <limit> element");  // urdfdom rejects this itself; kept for safety
  if (limits->lower > limits->upper)
    throw fail("<limit lower=\"", limits->lower, "\" upper=\"", limits->upper, "\"> has lower > upper");
  if (limits->lower < limits->upper) {
    spec.lower = limits->lower;
    spec.upper = limits->upper;
  } else if (options.require_limits) {
    throw fail("<limit lower=\"", limits->lower, "\" upper=\"", limits->upper,
               "\"> gives no position range (set lower < upper, or UrdfChainOptions::require_limits = false)");
  }
  if (options.require_limits && limits->velocity == 0.0)
    throw fail("<limit velocity=\"0\"> gives no velocity limit (or set UrdfChainOptions::require_limits = false)");
  return spec;
}

}  // namespace detail

namespace detail {

// Parses the URDF document `xml` and finds the path from the options' base link to their tip link:
// returns use(model, base, path), with path the joints from the base down to the tip. The model
// lives while `use` runs. Errors: see above.
template <class Use>
auto withUrdfPath(const std::string& xml, const UrdfChainOptions& options, std::string_view source_name, Use&& use) {
  const auto fail = [&](auto&&... args) {
    return ParseError(formatMessage(source_name, ": ", std::forward<decltype(args)>(args)...));
  };
  if (const std::size_t depth = xmlNestingDepth(xml); depth > kMaxUrdfNesting)
    throw fail("elements nested ", depth, " deep, more than ", kMaxUrdfNesting,
               " (the XML parser recurses once per level)");
  rejectJointCycles(xml, source_name);
  urdf::ModelInterfaceSharedPtr model;
  {
    UrdfdomLog::Capture capture;
    model = urdf::parseURDF(xml);
    if (!model) {
      const std::string& why = capture.text();
      throw fail("not a valid URDF (urdfdom: ", why.empty() ? std::string("no message") : why, ")");
    }
  }
  const UrdfModelGuard free_links(model);

  urdf::LinkConstSharedPtr base = options.base_link.empty() ? model->getRoot() : model->getLink(options.base_link);
  if (!base) throw fail("no link '", options.base_link, "' (UrdfChainOptions::base_link)");

  urdf::LinkConstSharedPtr tip;
  if (options.tip_link.empty()) {
    std::vector<std::string> leaves = collectLeaves(*base, source_name);
    if (leaves.size() != 1) {
      std::sort(leaves.begin(), leaves.end());
      std::string names;
      for (const auto& name : leaves) names += (names.empty() ? "'" : ", '") + name + "'";
      throw fail("the tree below '", base->name, "' branches into the leaves ", names,
                 "; choose one with UrdfChainOptions::tip_link");
    }
    tip = model->getLink(leaves.front());
  } else {
    tip = model->getLink(options.tip_link);
    if (!tip) throw fail("no link '", options.tip_link, "' (UrdfChainOptions::tip_link)");
  }
  if (tip->name == base->name) throw fail("the base and tip are the same link '", base->name, "'");

  std::vector<const urdf::Joint*> path;  // tip to base, reversed below
  for (const urdf::Link* link = tip.get(); link->name != base->name;) {
    const urdf::JointSharedPtr& joint = link->parent_joint;
    if (!joint)
      throw fail("link '", tip->name, "' (tip) is not below link '", base->name, "' (base) in the kinematic tree");
    if (path.size() == model->links_.size())  // urdfdom accepts a cycle of links that does not hold the root
      throw fail("the parent joints above link '", tip->name, "' (tip) form a cycle through link '", link->name, "'");
    path.push_back(joint.get());
    const urdf::LinkConstSharedPtr parent = model->getLink(joint->parent_link_name);
    if (!parent) throw fail("joint '", joint->name, "': no parent link '", joint->parent_link_name, "'");
    link = parent.get();
  }
  std::reverse(path.begin(), path.end());
  return use(static_cast<const urdf::ModelInterface&>(*model), static_cast<const urdf::Link&>(*base),
             static_cast<const std::vector<const urdf::Joint*>&>(path));
}

// The text of the URDF file at `path`; ParseError when it is missing or unreadable.
inline std::string readUrdfFile(const std::filesystem::path& path) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error))
    throw ParseError(formatMessage(path.string(), ": no such URDF file"));
  std::ifstream in(path, std::ios::binary);
  std::string text;
  if (in) text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  if (!in.is_open() || in.bad()) throw ParseError(formatMessage(path.string(), ": the URDF file cannot be read"));
  return text;
}

}  // namespace detail

// The chain of the URDF document `xml` in the scalar type Scalar (double, float or ceres::Jet; the
// chain is built in double and cast); source_name names it in error messages. Errors: see above.
template <class Scalar = double>
SerialChain<Scalar> parseUrdfChain(const std::string& xml, const UrdfChainOptions& options = {},
                                   std::string_view source_name = "<string>") {
  return detail::withUrdfPath(
      xml, options, source_name,
      [&](const urdf::ModelInterface&, const urdf::Link& base, const std::vector<const urdf::Joint*>& path) {
        std::vector<JointSpec> specs;
        for (const urdf::Joint* joint : path) specs.push_back(detail::jointSpecFromUrdf(*joint, options, source_name));
        try {
          if constexpr (std::is_same_v<Scalar, double>)
            return SerialChain<double>::fromJoints(base.name, specs);
          else
            return SerialChain<double>::fromJoints(base.name, specs).template cast<Scalar>();
        } catch (const InvalidArgument& error) {
          throw ParseError(formatMessage(source_name, ": ", error.what()));
        }
      });
}

// The chain of the URDF file at `path`. Errors: see above; an unreadable file is a ParseError too.
template <class Scalar = double>
SerialChain<Scalar> loadUrdfChain(const std::filesystem::path& path, const UrdfChainOptions& options = {}) {
  return parseUrdfChain<Scalar>(detail::readUrdfFile(path), options, path.string());
}

}  // namespace dse
