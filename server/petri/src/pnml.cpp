#include "cellvisor/petri/pnml.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <fstream>
#include <optional>
#include <pugixml.hpp>
#include <set>
#include <sstream>
#include <unordered_map>
#include <vector>

namespace cellvisor::petri {

namespace {

constexpr const char* kPnmlNs = "http://www.pnml.org/version-2009/grammar/pnml";
constexpr const char* kPtNet = "http://www.pnml.org/version-2009/grammar/ptnet";
constexpr const char* kTool = "cellvisor";
constexpr const char* kToolVersion = "1";
constexpr std::uint64_t kMaxTokens = 0xffffffffull;
// Pages nest; deeper than this is no model anyone draws, and the limit keeps the reader's
// work and memory proportional to what it reports.
constexpr std::size_t kMaxPageDepth = 64;

// Element names without a namespace prefix: PNML files come both with a default namespace and
// with a "pnml:" prefix.
std::string_view local(const pugi::xml_node& n) {
  std::string_view s = n.name();
  const auto colon = s.find(':');
  return colon == std::string_view::npos ? s : s.substr(colon + 1);
}

pugi::xml_node child(const pugi::xml_node& n, std::string_view name) {
  for (pugi::xml_node c : n.children()) {
    if (c.type() == pugi::node_element && local(c) == name) return c;
  }
  return {};
}

std::string trim(std::string_view s) {
  std::size_t a = 0;
  std::size_t b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return std::string(s.substr(a, b - a));
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// The text of a label: <label><text>...</text></label>, or the label's own text.
std::string label_text(const pugi::xml_node& label) {
  if (!label) return {};
  if (pugi::xml_node t = child(label, "text")) return trim(t.text().get());
  return trim(label.text().get());
}

// A label value given as <x value="..."/>, <x><text>...</text></x> or <x>...</x>.
std::string label_value(const pugi::xml_node& label) {
  if (pugi::xml_attribute v = label.attribute("value")) return trim(v.value());
  return label_text(label);
}

std::string describe(std::string_view kind, std::string_view id) {
  return std::string(kind) + " id \"" + std::string(id) + "\"";
}

// Counts are 32-bit (Tokens); a number that does not fit is refused as out of range, not as
// malformed, so the message says what is wrong with it.
std::uint64_t parse_count(const std::string& text, const std::string& where, const char* what,
                          std::uint64_t min) {
  const bool digits = !text.empty() && std::all_of(text.begin(), text.end(),
                                                   [](char c) { return c >= '0' && c <= '9'; });
  if (!digits) {
    throw PnmlError("pnml: " + where + ": " + what + " \"" + text + "\" is not " +
                    (min == 0 ? "a non-negative" : "a positive") +
                    " integer (a P/T net counts plain tokens)");
  }
  std::uint64_t v = 0;
  const auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec == std::errc::result_out_of_range || v > kMaxTokens) {
    throw PnmlError("pnml: " + where + ": " + what + " \"" + text + "\" is out of range (at most " +
                    std::to_string(kMaxTokens) + ")");
  }
  if (ec != std::errc() || ptr != text.data() + text.size() || v < min) {
    throw PnmlError("pnml: " + where + ": " + what + " \"" + text + "\" is not " +
                    (min == 0 ? "a non-negative" : "a positive") +
                    " integer (a P/T net counts plain tokens)");
  }
  return v;
}

struct RawNode {
  std::string id;
  std::string name;
  pugi::xml_node xml;
};

enum class ArcKind { normal, inhibitor, read, fail };

struct RawArc {
  std::string id;
  std::string source;
  std::string target;
  Tokens weight = 1;
  ArcKind kind = ArcKind::normal;
  std::string fail_code;  // a fail arc's failure code ("fail:timeout"); empty: every other code
};

// Elements of a high-level or coloured net: a P/T importer would have to drop their meaning.
const std::set<std::string_view> kHighLevel = {
    "hlinitialMarking", "hlinscription", "condition", "declaration", "declarations",
    "structure",        "type",          "sort",      "variable",    "term"};

class Reader {
 public:
  Net read(const pugi::xml_document& doc) {
    pugi::xml_node root = doc.document_element();
    if (!root || local(root) != "pnml") {
      throw PnmlError(std::string("pnml: the document element is <") + (root ? root.name() : "") +
                      ">, not <pnml>");
    }
    std::vector<pugi::xml_node> nets;
    for (pugi::xml_node c : root.children()) {
      if (c.type() == pugi::node_element && local(c) == "net") nets.push_back(c);
    }
    if (nets.size() != 1) {
      throw PnmlError("pnml: the document holds " + std::to_string(nets.size()) +
                      " nets; exactly one is expected");
    }
    const pugi::xml_node net = nets.front();
    net_id_ = net.attribute("id").value();
    check_type(net);
    for (pugi::xml_node c : net.children()) {
      if (c.type() != pugi::node_element) continue;
      const std::string_view n = local(c);
      if (n == "page") {
        page(c, 1);
      } else if (n == "place" || n == "transition" || n == "arc" || n == "referencePlace" ||
                 n == "referenceTransition") {
        throw PnmlError("pnml: net \"" + net_id_ + "\": <" + std::string(n) +
                        "> outside a <page> (ISO/IEC 15909-2 puts every object on a page)");
      } else if (kHighLevel.count(n)) {
        high_level(c, "net \"" + net_id_ + "\"");
      }
    }
    return build();
  }

 private:
  void check_type(const pugi::xml_node& net) {
    const std::string type = net.attribute("type").value();
    if (type.empty()) {
      throw PnmlError("pnml: net \"" + net_id_ + "\" has no type attribute; expected \"" + kPtNet +
                      "\"");
    }
    std::string t = type;
    if (t.size() > 5 && t.compare(t.size() - 5, 5, ".pntd") == 0) t.resize(t.size() - 5);
    const bool ptnet = t == kPtNet || t == "http://www.informatik.hu-berlin.de/top/pntd/ptNetb";
    if (ptnet) return;
    std::string kind = "a net type cellvisor does not know";
    if (t.find("symmetricnet") != std::string::npos) {
      kind = "a symmetric (coloured) net";
    } else if (t.find("highlevelnet") != std::string::npos) {
      kind = "a high-level net";
    } else if (t.find("pt-hlpng") != std::string::npos) {
      kind = "a P/T net in high-level notation";
    }
    throw PnmlError("pnml: net \"" + net_id_ + "\" has type \"" + type + "\" (" + kind +
                    "); only Place/Transition nets (" + kPtNet + ") can be imported");
  }

  [[noreturn]] void high_level(const pugi::xml_node& n, const std::string& where) {
    throw PnmlError("pnml: " + where + ": <" + std::string(local(n)) +
                    "> is a high-level net construct that a Place/Transition net cannot "
                    "represent");
  }

  void claim(const std::string& id, const char* kind) {
    if (id.empty()) throw PnmlError(std::string("pnml: a <") + kind + "> without an id");
    if (!ids_.insert(id).second) {
      throw PnmlError("pnml: id \"" + id + "\" is used twice (ids must be unique in a document)");
    }
  }

  void page(const pugi::xml_node& pg, std::size_t depth) {
    if (depth > kMaxPageDepth) {
      throw PnmlError("pnml: page id \"" + std::string(pg.attribute("id").value()) +
                      "\" is nested " + std::to_string(depth) + " pages deep; at most " +
                      std::to_string(kMaxPageDepth) + " levels are read");
    }
    claim(pg.attribute("id").value(), "page");
    for (pugi::xml_node c : pg.children()) {
      if (c.type() != pugi::node_element) continue;
      const std::string_view n = local(c);
      const std::string id = c.attribute("id").value();
      if (n == "page") {
        page(c, depth + 1);
      } else if (n == "place") {
        claim(id, "place");
        node_checks(c, describe("place", id));
        places_.push_back({id, label_text(child(c, "name")), c});
      } else if (n == "transition") {
        claim(id, "transition");
        node_checks(c, describe("transition", id));
        transitions_.push_back({id, label_text(child(c, "name")), c});
      } else if (n == "referencePlace" || n == "referenceTransition") {
        claim(id, n == "referencePlace" ? "referencePlace" : "referenceTransition");
        const std::string ref = c.attribute("ref").value();
        if (ref.empty()) {
          throw PnmlError("pnml: " + describe(std::string(n), id) + " has no ref attribute");
        }
        refs_[id] = ref;
      } else if (n == "arc") {
        claim(id, "arc");
        arcs_.push_back(arc(c, id));
      } else if (kHighLevel.count(n)) {
        high_level(c, "page \"" + std::string(pg.attribute("id").value()) + "\"");
      }
    }
  }

  void node_checks(const pugi::xml_node& n, const std::string& where) {
    for (pugi::xml_node c : n.children()) {
      if (c.type() == pugi::node_element && kHighLevel.count(local(c))) high_level(c, where);
    }
  }

  // The arc kinds' spellings in the dialects cellvisor reads; empty when not one of them.
  static std::optional<ArcKind> arc_kind(const std::string& kind) {
    if (kind.empty() || kind == "normal" || kind == "regular" || kind == "ordinary") {
      return ArcKind::normal;
    }
    if (kind == "inhibitor" || kind == "inhibitorarc" || kind == "inhibitor_arc" ||
        kind == "tapninhibitor") {
      return ArcKind::inhibitor;
    }
    if (kind == "read" || kind == "test" || kind == "readarc") return ArcKind::read;
    if (kind == "fail") return ArcKind::fail;
    return std::nullopt;
  }

  RawArc arc(const pugi::xml_node& a, const std::string& id) {
    RawArc r;
    r.id = id;
    r.source = a.attribute("source").value();
    r.target = a.attribute("target").value();
    const std::string where = describe("arc", id);
    if (r.source.empty() || r.target.empty()) {
      throw PnmlError("pnml: " + where + " needs both a source and a target");
    }
    // Every place the arc's kind may be written: TAPAAL puts it in a type="..." attribute of
    // the arc, PIPE and others in a <type>/<arctype> label or a tool's own element. They
    // must agree; one that is not understood is refused rather than read as a normal arc.
    std::vector<std::pair<std::string, std::string>> kinds;  // (spelling, where it was found)
    if (pugi::xml_attribute ta = a.attribute("type"))
      kinds.emplace_back(lower(trim(ta.value())), "attribute type");
    bool weighted = false;
    if (pugi::xml_attribute wa = a.attribute("weight")) {
      r.weight = static_cast<Tokens>(parse_count(trim(wa.value()), where, "weight", 1));
      weighted = true;
    }
    for (pugi::xml_node c : a.children()) {
      if (c.type() != pugi::node_element) continue;
      const std::string_view n = local(c);
      if (n == "inscription") {
        const auto w = static_cast<Tokens>(parse_count(label_text(c), where, "inscription", 1));
        if (weighted && w != r.weight) {
          throw PnmlError("pnml: " + where + ": the weight attribute says " +
                          std::to_string(r.weight) + " but the inscription says " +
                          std::to_string(w));
        }
        r.weight = w;
      } else if (n == "type" || n == "arctype" || n == "arcType") {
        // The arc-type label written by several editors (e.g. <type value="inhibitor"/>).
        kinds.emplace_back(lower(label_value(c)), "<" + std::string(n) + ">");
      } else if (n == "toolspecific") {
        for (pugi::xml_node t : c.children()) {
          const std::string_view tn = local(t);
          if (tn == "type" || tn == "arctype" || tn == "arcType") {
            kinds.emplace_back(lower(label_value(t)), "<toolspecific><" + std::string(tn) + ">");
          }
        }
      } else if (kHighLevel.count(n)) {
        high_level(c, where);
      }
    }
    std::optional<ArcKind> kind;
    std::string first;
    for (const auto& [written, found] : kinds) {
      // cellvisor's own spelling of a failure route's arc: "fail:<code>".
      std::string spelling = written;
      if (spelling.rfind("fail:", 0) == 0 && spelling.size() > 5) {
        r.fail_code = spelling.substr(5);
        spelling = "fail";
      }
      const std::optional<ArcKind> k = arc_kind(spelling);
      if (!k) {
        throw PnmlError("pnml: " + where + " has arc type \"" + spelling +
                        "\", which a Place/Transition net cannot represent (supported: normal, "
                        "inhibitor, read)");
      }
      if (kind && *kind != *k) {
        throw PnmlError("pnml: " + where + ": its " + found + " says \"" + spelling +
                        "\" but its " + first + " says otherwise");
      }
      if (!kind) first = found;
      kind = k;
    }
    r.kind = kind.value_or(ArcKind::normal);
    return r;
  }

  // Follows reference nodes to the place or transition they stand for.
  std::string resolve(const std::string& id, const std::string& arc_id) {
    std::string cur = id;
    for (std::size_t hops = 0; hops <= refs_.size(); ++hops) {
      auto it = refs_.find(cur);
      if (it == refs_.end()) return cur;
      cur = it->second;
    }
    throw PnmlError("pnml: " + describe("arc", arc_id) + ": the reference nodes from \"" + id +
                    "\" form a cycle");
  }

  std::string unique_name(const RawNode& n, std::set<std::string>& used, const char* kind) {
    const std::string name = n.name.empty() ? n.id : n.name;
    if (!used.insert(name).second) {
      throw PnmlError("pnml: " + describe(kind, n.id) + ": name \"" + name +
                      "\" is already used by another " + kind +
                      " (cellvisor identifies nodes by name)");
    }
    return name;
  }

  static pugi::xml_node own_tool(const pugi::xml_node& n) {
    for (pugi::xml_node c : n.children()) {
      if (local(c) == "toolspecific" && std::string_view(c.attribute("tool").value()) == kTool) {
        return c;
      }
    }
    return {};
  }

  Net build() {
    Net net;
    std::unordered_map<std::string, PlaceId> place_of;
    std::unordered_map<std::string, TransitionId> trans_of;
    std::set<std::string> used;
    for (const RawNode& p : places_) {
      const std::string where = describe("place", p.id);
      Place pl;
      pl.name = unique_name(p, used, "place");
      if (pugi::xml_node m = child(p.xml, "initialMarking")) {
        pl.initial = static_cast<Tokens>(parse_count(label_text(m), where, "initialMarking", 0));
      }
      if (pugi::xml_node tool = own_tool(p.xml)) {
        if (pugi::xml_node c = child(tool, "capacity")) {
          pl.capacity = static_cast<Tokens>(parse_count(label_value(c), where, "capacity", 0));
        }
        if (pugi::xml_node r = child(tool, "resource")) pl.resource = label_value(r) != "false";
      }
      try {
        place_of[p.id] = net.add_place(std::move(pl));
      } catch (const PnmlError&) {
        throw;
      } catch (const NetError& e) {
        throw PnmlError("pnml: " + where + ": " + e.what());
      }
    }
    used.clear();
    std::vector<Transition> ts;
    for (const RawNode& t : transitions_) {
      const std::string where = describe("transition", t.id);
      Transition tr;
      tr.name = unique_name(t, used, "transition");
      if (pugi::xml_node tool = own_tool(t.xml)) {
        if (pugi::xml_node pr = child(tool, "priority")) {
          const std::string v = label_value(pr);
          int x = 0;
          auto [ptr, ec] = std::from_chars(v.data(), v.data() + v.size(), x);
          if (v.empty() || ec != std::errc() || ptr != v.data() + v.size()) {
            throw PnmlError("pnml: " + where + ": priority \"" + v + "\" is not an integer");
          }
          tr.priority = x;
        }
        if (pugi::xml_node tk = child(tool, "task")) tr.task = label_value(tk) != "false";
      }
      trans_of[t.id] = static_cast<TransitionId>(ts.size());
      ts.push_back(std::move(tr));
    }
    // Parallel arcs add up, in checked arithmetic: a sum beyond 32 bits is refused.
    auto add_arc = [&](std::vector<Arc>& v, PlaceId p, Tokens w, const RawArc& a,
                       const char* kind) {
      for (Arc& x : v) {
        if (x.place == p) {
          if (x.weight > kMaxTokens - w) {
            throw PnmlError("pnml: " + describe("arc", a.id) + ": the parallel " + kind +
                            " arcs between \"" + a.source + "\" and \"" + a.target +
                            "\" add up to " + std::to_string(std::uint64_t{x.weight} + w) +
                            ", out of range (at most " + std::to_string(kMaxTokens) + ")");
          }
          x.weight += w;
          return;
        }
      }
      v.push_back({p, w});
    };
    for (const RawArc& a : arcs_) {
      const std::string where = describe("arc", a.id);
      const std::string src = resolve(a.source, a.id);
      const std::string dst = resolve(a.target, a.id);
      const bool sp = place_of.count(src) != 0;
      const bool st = trans_of.count(src) != 0;
      const bool dp = place_of.count(dst) != 0;
      const bool dt = trans_of.count(dst) != 0;
      if (!sp && !st)
        throw PnmlError("pnml: " + where + ": source \"" + a.source +
                        "\" is no place or transition");
      if (!dp && !dt)
        throw PnmlError("pnml: " + where + ": target \"" + a.target +
                        "\" is no place or transition");
      if (sp == dp) {
        throw PnmlError("pnml: " + where + " joins two " + (sp ? "places" : "transitions") +
                        "; arcs run between a place and a transition");
      }
      if (sp) {
        Transition& t = ts[trans_of[dst]];
        const PlaceId p = place_of[src];
        switch (a.kind) {
          case ArcKind::normal:
            add_arc(t.in, p, a.weight, a, "input");
            break;
          case ArcKind::inhibitor:
            add_arc(t.inhibit, p, a.weight, a, "inhibitor");
            break;
          case ArcKind::read:
            add_arc(t.in, p, a.weight, a, "input");
            add_arc(t.out, p, a.weight, a, "output");
            break;
          case ArcKind::fail:
            throw PnmlError("pnml: " + where +
                            ": a fail arc must run from a transition to a place");
        }
      } else {
        Transition& t = ts[trans_of[src]];
        const PlaceId p = place_of[dst];
        switch (a.kind) {
          case ArcKind::normal:
            add_arc(t.out, p, a.weight, a, "output");
            break;
          case ArcKind::fail:
            if (a.fail_code.empty()) {
              add_arc(t.fail_out, p, a.weight, a, "fail");
            } else {
              auto route =
                  std::find_if(t.fail_routes.begin(), t.fail_routes.end(),
                               [&](const FailureRoute& r) { return r.code == a.fail_code; });
              if (route == t.fail_routes.end())
                route = t.fail_routes.insert(t.fail_routes.end(), FailureRoute{a.fail_code, {}});
              add_arc(route->out, p, a.weight, a, "fail");
            }
            break;
          case ArcKind::inhibitor:
          case ArcKind::read:
            throw PnmlError("pnml: " + where +
                            ": an inhibitor or read arc must run from a place to a transition");
        }
      }
    }
    for (std::size_t i = 0; i < ts.size(); ++i) {
      try {
        net.add_transition(std::move(ts[i]));
      } catch (const NetError& e) {
        throw PnmlError("pnml: " + describe("transition", transitions_[i].id) + ": " + e.what());
      }
    }
    return net;
  }

  std::string net_id_;
  std::set<std::string> ids_;
  std::vector<RawNode> places_;
  std::vector<RawNode> transitions_;
  std::vector<RawArc> arcs_;
  std::unordered_map<std::string, std::string> refs_;  // reference node -> what it refers to
};

std::size_t line_of(std::string_view text, std::ptrdiff_t offset) {
  const auto end = static_cast<std::size_t>(
      std::clamp<std::ptrdiff_t>(offset, 0, static_cast<std::ptrdiff_t>(text.size())));
  return 1 + static_cast<std::size_t>(
                 std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(end), '\n'));
}

bool is_ncname(std::string_view s) {
  if (s.empty()) return false;
  auto start = [](unsigned char c) { return std::isalpha(c) || c == '_' || c >= 0x80; };
  auto rest = [&](unsigned char c) { return start(c) || std::isdigit(c) || c == '-' || c == '.'; };
  if (!start(static_cast<unsigned char>(s[0]))) return false;
  return std::all_of(s.begin() + 1, s.end(),
                     [&](char c) { return rest(static_cast<unsigned char>(c)); });
}

std::string number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

void text_label(pugi::xml_node parent, const char* label, const std::string& text) {
  parent.append_child(label).append_child("text").text().set(text.c_str());
}

void position(pugi::xml_node node, const PnmlPosition& p) {
  pugi::xml_node pos = node.append_child("graphics").append_child("position");
  pos.append_attribute("x").set_value(number(p.x).c_str());
  pos.append_attribute("y").set_value(number(p.y).c_str());
}

pugi::xml_node tool(pugi::xml_node node) {
  pugi::xml_node t = node.append_child("toolspecific");
  t.append_attribute("tool").set_value(kTool);
  t.append_attribute("version").set_value(kToolVersion);
  return t;
}

}  // namespace

Net read_pnml(std::string_view xml) {
  pugi::xml_document doc;
  const pugi::xml_parse_result res =
      doc.load_buffer(xml.data(), xml.size(), pugi::parse_default, pugi::encoding_utf8);
  if (!res) {
    throw PnmlError("pnml: line " + std::to_string(line_of(xml, res.offset)) +
                    ": malformed XML: " + res.description());
  }
  return Reader().read(doc);
}

Net read_pnml_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw PnmlError(path + ": cannot open the file");
  std::ostringstream ss;
  ss << in.rdbuf();
  try {
    return read_pnml(ss.str());
  } catch (const NetError& e) {
    throw PnmlError(path + ": " + e.what());
  }
}

std::string write_pnml(const Net& net, const PnmlOptions& options) {
  pugi::xml_document doc;
  pugi::xml_node decl = doc.append_child(pugi::node_declaration);
  decl.append_attribute("version").set_value("1.0");
  decl.append_attribute("encoding").set_value("UTF-8");
  pugi::xml_node root = doc.append_child("pnml");
  root.append_attribute("xmlns").set_value(kPnmlNs);
  // The net id must be an XML id; a cell name such as "cell 2" is adapted rather than refused.
  std::string net_id = options.net_id.empty() ? std::string("net") : options.net_id;
  if (!is_ncname(net_id)) {
    for (char& ch : net_id) {
      const auto u = static_cast<unsigned char>(ch);
      if (!(std::isalnum(u) || ch == '_' || ch == '-' || ch == '.' || u >= 0x80)) ch = '_';
    }
    if (!is_ncname(net_id)) net_id = "_" + net_id;
  }
  pugi::xml_node n = root.append_child("net");
  n.append_attribute("id").set_value(net_id.c_str());
  n.append_attribute("type").set_value(kPtNet);
  if (!options.name.empty()) text_label(n, "name", options.name);
  pugi::xml_node page = n.append_child("page");
  page.append_attribute("id").set_value((net_id + ".page").c_str());

  // Ids are the names where those are valid, unique XML ids; otherwise generated ones.
  std::set<std::string> used{net_id, net_id + ".page"};
  auto make_id = [&](const std::string& name, const char* prefix, std::size_t i) {
    if (is_ncname(name) && used.insert(name).second) return name;
    for (std::size_t k = 0;; ++k) {
      std::string id = std::string(prefix) + std::to_string(i) + (k ? "_" + std::to_string(k) : "");
      if (used.insert(id).second) return id;
    }
  };
  std::vector<std::string> pid(net.place_count());
  std::vector<std::string> tid(net.transition_count());
  for (PlaceId p = 0; p < net.place_count(); ++p) pid[p] = make_id(net.place(p).name, "p", p);
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    tid[t] = make_id(net.transition(t).name, "t", t);
  }

  for (PlaceId p = 0; p < net.place_count(); ++p) {
    const Place& pl = net.place(p);
    pugi::xml_node x = page.append_child("place");
    x.append_attribute("id").set_value(pid[p].c_str());
    text_label(x, "name", pl.name);
    if (auto it = options.place_positions.find(pl.name); it != options.place_positions.end()) {
      position(x, it->second);
    }
    if (pl.initial != 0) text_label(x, "initialMarking", std::to_string(pl.initial));
    if (pl.capacity || pl.resource) {
      pugi::xml_node t = tool(x);
      if (pl.capacity) t.append_child("capacity").text().set(std::to_string(*pl.capacity).c_str());
      if (pl.resource) t.append_child("resource").text().set("true");
    }
  }
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    const Transition& tr = net.transition(t);
    pugi::xml_node x = page.append_child("transition");
    x.append_attribute("id").set_value(tid[t].c_str());
    text_label(x, "name", tr.name);
    if (auto it = options.transition_positions.find(tr.name);
        it != options.transition_positions.end()) {
      position(x, it->second);
    }
    if (tr.priority != 0 || tr.task) {
      pugi::xml_node ts = tool(x);
      if (tr.priority != 0)
        ts.append_child("priority").text().set(std::to_string(tr.priority).c_str());
      if (tr.task) ts.append_child("task").text().set("true");
    }
  }
  std::size_t arc_no = 0;
  auto arc = [&](const std::string& src, const std::string& dst, Tokens w, const char* kind) {
    pugi::xml_node a = page.append_child("arc");
    a.append_attribute("id").set_value(make_id("", "a", arc_no++).c_str());
    a.append_attribute("source").set_value(src.c_str());
    a.append_attribute("target").set_value(dst.c_str());
    if (w != 1) text_label(a, "inscription", std::to_string(w));
    if (kind != nullptr) tool(a).append_child("arctype").text().set(kind);
  };
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    const Transition& tr = net.transition(t);
    for (const Arc& a : tr.in) arc(pid[a.place], tid[t], a.weight, nullptr);
    for (const Arc& a : tr.out) arc(tid[t], pid[a.place], a.weight, nullptr);
    for (const Arc& a : tr.inhibit) arc(pid[a.place], tid[t], a.weight, "inhibitor");
    for (const Arc& a : tr.fail_out) arc(tid[t], pid[a.place], a.weight, "fail");
    for (const FailureRoute& r : tr.fail_routes)
      for (const Arc& a : r.out) arc(tid[t], pid[a.place], a.weight, ("fail:" + r.code).c_str());
  }
  std::ostringstream out;
  doc.save(out, "  ", pugi::format_default, pugi::encoding_utf8);
  return out.str();
}

}  // namespace cellvisor::petri
