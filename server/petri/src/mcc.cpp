#include <cellvisor/petri/mcc.hpp>
#include <fstream>
#include <pugixml.hpp>
#include <sstream>

namespace cellvisor::petri {

namespace {

using Op = Formula::Op;

// Deep enough for any contest formula, shallow enough for the stack.
constexpr int kMaxDepth = 256;

std::string_view local(const pugi::xml_node& n) {
  std::string_view s = n.name();
  const auto colon = s.find(':');
  return colon == std::string_view::npos ? s : s.substr(colon + 1);
}

std::vector<pugi::xml_node> elements(const pugi::xml_node& n) {
  std::vector<pugi::xml_node> out;
  for (pugi::xml_node c : n.children()) {
    if (c.type() == pugi::node_element) out.push_back(c);
  }
  return out;
}

pugi::xml_node only_child(const pugi::xml_node& n, const std::string& id) {
  const auto cs = elements(n);
  if (cs.size() != 1)
    throw PropertyError(id, "<" + std::string(local(n)) + "> must have exactly one element, not " +
                                std::to_string(cs.size()));
  return cs.front();
}

std::string text_of(const pugi::xml_node& n) {
  std::string s = n.text().get();
  const auto a = s.find_first_not_of(" \t\r\n");
  const auto b = s.find_last_not_of(" \t\r\n");
  return a == std::string::npos ? std::string() : s.substr(a, b - a + 1);
}

struct Reader {
  const Net& net;
  std::string id;

  PlaceId place(const pugi::xml_node& n) {
    const std::string name = text_of(n);
    const auto p = net.find_place(name);
    if (!p) throw PropertyError(id, "no place \"" + name + "\"");
    return *p;
  }

  TokenSum integer(const pugi::xml_node& n) {
    TokenSum s;
    const std::string_view k = local(n);
    if (k == "integer-constant") {
      const std::string t = text_of(n);
      try {
        std::size_t used = 0;
        s.constant = std::stoll(t, &used);
        // As in the JSON form: far from where a sum of 32-bit counts could overflow.
        if (used != t.size() || s.constant < -(std::int64_t{1} << 40) ||
            s.constant > (std::int64_t{1} << 40))
          throw std::invalid_argument(t);
      } catch (const std::exception&) {
        throw PropertyError(id, "<integer-constant> \"" + t + "\" is not an integer within +-2^40");
      }
      return s;
    }
    if (k == "tokens-count") {
      for (const auto& c : elements(n)) {
        if (local(c) != "place")
          throw PropertyError(id, "<tokens-count> holds <place> elements only");
        s.places.emplace_back(place(c), 1);
      }
      if (s.places.empty()) throw PropertyError(id, "<tokens-count> names no place");
      return s;
    }
    throw PropertyError(id, "<" + std::string(k) + "> is not an integer expression");
  }

  // A path formula under <all-paths> / <exists-path>.
  Formula path(const pugi::xml_node& n, bool all, int depth) {
    const std::string_view k = local(n);
    if (k == "globally" || k == "finally" || k == "next") {
      const Op op = k == "globally"  ? (all ? Op::ag : Op::eg)
                    : k == "finally" ? (all ? Op::af : Op::ef)
                                     : (all ? Op::ax : Op::ex);
      return Formula::unary(op, state(only_child(n, id), depth + 1));
    }
    if (k == "until") {
      pugi::xml_node before, reach;
      for (const auto& c : elements(n)) {
        if (local(c) == "before") before = c;
        if (local(c) == "reach") reach = c;
      }
      if (!before || !reach) throw PropertyError(id, "<until> needs <before> and <reach>");
      return Formula::binary(all ? Op::au : Op::eu, state(only_child(before, id), depth + 1),
                             state(only_child(reach, id), depth + 1));
    }
    throw PropertyError(id, "<" + std::string(k) + "> is not a CTL path formula (LTL is not read)");
  }

  Formula state(const pugi::xml_node& n, int depth) {
    if (depth > kMaxDepth) throw PropertyError(id, "the formula nests deeper than 256 levels");
    const std::string_view k = local(n);
    if (k == "all-paths" || k == "exists-path")
      return path(only_child(n, id), k == "all-paths", depth);
    if (k == "negation") return Formula::unary(Op::negation, state(only_child(n, id), depth + 1));
    if (k == "conjunction" || k == "disjunction") {
      std::vector<Formula> args;
      for (const auto& c : elements(n)) args.push_back(state(c, depth + 1));
      return Formula::all(k == "conjunction" ? Op::conjunction : Op::disjunction, std::move(args));
    }
    if (k == "true" || k == "false") return Formula::truth(k == "true");
    if (k == "is-fireable") {
      std::vector<TransitionId> ts;
      for (const auto& c : elements(n)) {
        const std::string name = text_of(c);
        const auto t = net.find_transition(name);
        if (local(c) != "transition" || !t)
          throw PropertyError(id, "no transition \"" + name + "\"");
        ts.push_back(*t);
      }
      return Formula::enabled_any(std::move(ts));
    }
    if (k == "integer-le" || k == "integer-lt" || k == "integer-eq" || k == "integer-ge" ||
        k == "integer-gt" || k == "integer-ne") {
      const auto cs = elements(n);
      if (cs.size() != 2) throw PropertyError(id, "<" + std::string(k) + "> compares two integers");
      const Compare c = k == "integer-le"   ? Compare::le
                        : k == "integer-lt" ? Compare::lt
                        : k == "integer-eq" ? Compare::eq
                        : k == "integer-ge" ? Compare::ge
                        : k == "integer-gt" ? Compare::gt
                                            : Compare::ne;
      return Formula::compare(integer(cs[0]), c, integer(cs[1]));
    }
    throw PropertyError(id, "<" + std::string(k) + "> is not a state formula");
  }
};

}  // namespace

std::vector<MccProperty> read_mcc_properties(const Net& net, std::string_view xml) {
  pugi::xml_document doc;
  const pugi::xml_parse_result res =
      doc.load_buffer(xml.data(), xml.size(), pugi::parse_default, pugi::encoding_utf8);
  if (!res)
    throw PropertyError("", std::string("not well-formed XML at byte ") +
                                std::to_string(res.offset) + ": " + res.description());
  const pugi::xml_node root = doc.document_element();
  if (local(root) != "property-set")
    throw PropertyError("", "the root element is not <property-set>");
  std::vector<MccProperty> out;
  for (const auto& prop : elements(root)) {
    if (local(prop) != "property") continue;
    MccProperty p;
    pugi::xml_node formula;
    for (const auto& c : elements(prop)) {
      if (local(c) == "id") p.id = text_of(c);
      if (local(c) == "formula") formula = c;
    }
    if (p.id.empty()) throw PropertyError("property " + std::to_string(out.size() + 1), "no <id>");
    if (!formula) throw PropertyError(p.id, "no <formula>");
    Reader r{net, p.id};
    const pugi::xml_node f = only_child(formula, p.id);
    if (local(f) == "place-bound") {
      p.is_bound = true;
      for (const auto& c : elements(f)) p.places.push_back(r.place(c));
      if (p.places.empty()) throw PropertyError(p.id, "<place-bound> names no place");
    } else {
      p.formula = r.state(f, 0);
    }
    out.push_back(std::move(p));
  }
  return out;
}

std::vector<MccProperty> read_mcc_properties_file(const Net& net, const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw PropertyError(path, "cannot open the file");
  std::ostringstream ss;
  ss << in.rdbuf();
  try {
    return read_mcc_properties(net, ss.str());
  } catch (const PropertyError& e) {
    throw PropertyError(path, e.what());
  }
}

std::vector<std::string> mcc_answers(const Net& net, const std::vector<MccProperty>& properties,
                                     const AnalysisOptions& options) {
  std::vector<Formula> formulas;
  std::vector<std::vector<PlaceId>> sums;
  for (const MccProperty& p : properties) {
    if (p.is_bound)
      sums.push_back(p.places);
    else
      formulas.push_back(p.formula);
  }
  const auto answers =
      formulas.empty() ? std::vector<PropertyAnswer>{} : check_properties(net, formulas, options);
  const auto bounds = sums.empty() ? std::vector<BoundAnswer>{} : upper_bounds(net, sums, options);
  std::vector<std::string> out;
  std::size_t fi = 0, bi = 0;
  for (const MccProperty& p : properties) {
    const Answer& a = p.is_bound ? bounds[bi].answer : answers[fi].answer;
    std::string line = "FORMULA " + p.id + " ";
    if (a.verdict == Verdict::unknown) {
      line += "CANNOT_COMPUTE (" + std::string(to_string(a.limit)) + ")";
    } else if (p.is_bound) {
      line += std::to_string(bounds[bi].bound) + " TECHNIQUES EXPLICIT";
    } else {
      line += std::string(a.verdict == Verdict::holds ? "TRUE" : "FALSE") + " TECHNIQUES EXPLICIT";
    }
    (p.is_bound ? bi : fi)++;
    out.push_back(std::move(line));
  }
  return out;
}

}  // namespace cellvisor::petri
