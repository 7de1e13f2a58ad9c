#include <algorithm>
#include <cellvisor/server/diagnostic.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <regex>
#include <stdexcept>
#include <valijson/adapters/nlohmann_json_adapter.hpp>
#include <valijson/schema.hpp>
#include <valijson/schema_parser.hpp>
#include <valijson/validation_results.hpp>
#include <valijson/validator.hpp>

namespace cellvisor::server {

struct JsonSchema::Impl {
  valijson::Schema schema;
  nlohmann::json text;  // the schema as given, to say what a failed constraint allows
};

JsonSchema::JsonSchema(const nlohmann::json& schema) : impl_(std::make_unique<Impl>()) {
  impl_->text = schema;
  try {
    valijson::SchemaParser parser;
    valijson::adapters::NlohmannJsonAdapter adapter(schema);
    parser.populateSchema(adapter, impl_->schema);
  } catch (const std::exception& e) {
    throw std::invalid_argument(std::string("invalid JSON Schema: ") + e.what());
  }
}
JsonSchema::~JsonSchema() = default;
JsonSchema::JsonSchema(JsonSchema&&) noexcept = default;
JsonSchema& JsonSchema::operator=(JsonSchema&&) noexcept = default;

// valijson's context is {"<root>", "[key]", "[3]", ...}; turn it into a JSON pointer.
static std::string to_pointer(const std::vector<std::string>& context) {
  std::string p;
  for (const auto& c : context) {
    if (c == "<root>") continue;
    std::string token = c;
    if (token.size() >= 2 && token.front() == '[' && token.back() == ']')
      token = token.substr(1, token.size() - 2);
    p += "/" + pointer_token(token);
  }
  return p;
}

static bool is_summary(const std::string& description) {
  // valijson repeats a failure at every enclosing level with these words; the leaf says why.
  return description.rfind("Failed to validate", 0) == 0 ||
         description.find("could not be validated against") != std::string::npos;
}

namespace {

using nlohmann::json;

// Every subschema that applies at `tokens[i..]` below `s`, following local $refs, allOf, anyOf,
// oneOf, then, else, properties, patternProperties, additionalProperties and items.
void subschemas(const json& root, const json& s, const std::vector<std::string>& tokens,
                std::size_t i, std::vector<const json*>& out, int depth = 0) {
  if (!s.is_object() || depth > 32) return;
  if (auto ref = s.find("$ref"); ref != s.end() && ref->is_string()) {
    const std::string r = ref->get<std::string>();
    if (r.rfind("#", 0) != 0) return;
    try {
      subschemas(root, root.at(json::json_pointer(r.substr(1))), tokens, i, out, depth + 1);
    } catch (const std::exception&) {
    }
    return;
  }
  for (const char* k : {"allOf", "anyOf", "oneOf"})
    if (auto it = s.find(k); it != s.end() && it->is_array())
      for (const auto& sub : *it) subschemas(root, sub, tokens, i, out, depth + 1);
  for (const char* k : {"then", "else"})
    if (auto it = s.find(k); it != s.end()) subschemas(root, *it, tokens, i, out, depth + 1);
  if (i == tokens.size()) {
    out.push_back(&s);
    return;
  }
  const std::string& t = tokens[i];
  bool named = false;
  if (auto props = s.find("properties");
      props != s.end() && props->is_object() && props->contains(t)) {
    named = true;
    subschemas(root, (*props)[t], tokens, i + 1, out, depth + 1);
  }
  if (auto pats = s.find("patternProperties"); pats != s.end() && pats->is_object())
    for (auto& [pattern, sub] : pats->items()) {
      try {
        if (std::regex_search(t, std::regex(pattern))) {
          named = true;
          subschemas(root, sub, tokens, i + 1, out, depth + 1);
        }
      } catch (const std::regex_error&) {
      }
    }
  if (auto add = s.find("additionalProperties"); !named && add != s.end() && add->is_object())
    subschemas(root, *add, tokens, i + 1, out, depth + 1);
  if (auto items = s.find("items"); items != s.end()) {
    if (items->is_object())
      subschemas(root, *items, tokens, i + 1, out, depth + 1);
    else if (items->is_array() && !t.empty() &&
             std::all_of(t.begin(), t.end(), [](char c) { return c >= '0' && c <= '9'; })) {
      const std::size_t n = std::stoul(t);
      if (n < items->size()) subschemas(root, (*items)[n], tokens, i + 1, out, depth + 1);
    }
  }
}

std::vector<std::string> split_pointer(const std::string& pointer) {
  std::vector<std::string> tokens;
  try {
    const json::json_pointer p(pointer);
    for (json::json_pointer q = p; !q.empty(); q = q.parent_pointer())
      tokens.insert(tokens.begin(), q.back());
  } catch (const std::exception&) {
  }
  return tokens;
}

const char* type_words(const std::string& type) {
  if (type == "integer") return "an integer";
  if (type == "number") return "a number";
  if (type == "string") return "a string";
  if (type == "object") return "an object";
  if (type == "array") return "an array";
  if (type == "boolean") return "true or false";
  if (type == "null") return "null";
  return "a value of another type";
}

std::string type_of(const json& v) {
  if (v.is_number_integer()) return "an integer";
  if (v.is_number()) return "a number with a fraction";
  if (v.is_string()) return "a string";
  if (v.is_object()) return "an object";
  if (v.is_array()) return "an array";
  if (v.is_boolean()) return "true or false";
  return "null";
}

// valijson says which constraint failed, not what it allows; this adds that from the schema.
std::string explain(const std::string& message, const std::vector<const json*>& at,
                    const json* value) {
  auto find = [&](const char* key) -> const json* {
    for (const json* s : at)
      if (auto it = s->find(key); it != s->end()) return &*it;
    return nullptr;
  };
  if (message.rfind("Failed to match against any enum values", 0) == 0) {
    if (const json* e = find("enum"); e && e->is_array()) {
      std::vector<std::string> values;
      for (const auto& v : *e) values.push_back(v.dump());
      std::string list;
      for (std::size_t i = 0; i < values.size(); ++i)
        list += (i == 0 ? "" : i + 1 == values.size() ? " or " : ", ") + values[i];
      std::string m = "must be " + list;
      if (value) {
        m += " (not " + value->dump() + ")";
        if (value->is_string()) {
          std::vector<std::string> names;
          for (const auto& v : *e)
            if (v.is_string()) names.push_back(v.get<std::string>());
          m += did_you_mean(value->get<std::string>(), names);
        }
      }
      return m;
    }
  }
  if (message.rfind("Value type not permitted by 'type' constraint", 0) == 0) {
    if (const json* t = find("type")) {
      std::string expected;
      if (t->is_string())
        expected = type_words(t->get<std::string>());
      else if (t->is_array())
        for (std::size_t i = 0; i < t->size(); ++i)
          if ((*t)[i].is_string())
            expected += (i == 0               ? ""
                         : i + 1 == t->size() ? " or "
                                              : ", ") +
                        std::string(type_words((*t)[i].get<std::string>()));
      if (!expected.empty())
        return "expected " + expected + (value ? ", not " + type_of(*value) : "");
    }
  }
  // valijson prints bounds with six decimals; the schema's own number reads as written.
  auto bound = [&](const char* prefix, const char* key, const char* words) -> std::string {
    if (message.rfind(prefix, 0) != 0) return {};
    const json* b = find(key);
    if (!b || !b->is_number()) return {};
    return (value ? value->dump() + " is " : std::string("is ")) + words + " " + b->dump();
  };
  for (const auto& m :
       {bound("Expected number less than or equal to", "maximum", "above the maximum"),
        bound("Expected number less than", "exclusiveMaximum", "not below"),
        bound("Expected number greater than or equal to", "minimum", "below the minimum"),
        bound("Expected number greater than", "exclusiveMinimum", "not above")})
    if (!m.empty()) return m;
  static const std::string missing = "Missing required property '";
  if (message.rfind(missing, 0) == 0 && message.size() > missing.size() + 2) {
    const std::string name = message.substr(missing.size(), message.size() - missing.size() - 2);
    std::string m = "missing required member \"" + name + "\"";
    for (const json* s : at)
      if (auto props = s->find("properties"); props != s->end() && props->is_object())
        if (auto p = props->find(name); p != props->end() && p->is_object() &&
                                        p->contains("description") &&
                                        (*p)["description"].is_string()) {
          m += " (" + (*p)["description"].get<std::string>() + ")";
          break;
        }
    return m;
  }
  if (message.rfind("Failed to match regex specified by 'pattern' constraint", 0) == 0) {
    if (const json* p = find("pattern"); p && p->is_string())
      return (value ? value->dump() + " does not" : "does not") +
             std::string(" match the pattern ") + p->get<std::string>();
  }
  return message;
}

}  // namespace

std::vector<SchemaViolation> JsonSchema::validate(const nlohmann::json& document) const {
  valijson::Validator validator;
  valijson::ValidationResults results;
  valijson::adapters::NlohmannJsonAdapter adapter(document);
  if (validator.validate(impl_->schema, adapter, &results)) return {};
  std::vector<SchemaViolation> leaves, summaries;
  valijson::ValidationResults::Error error;
  while (results.popError(error)) {
    SchemaViolation v{to_pointer(error.context), error.description};
    (is_summary(error.description) ? summaries : leaves).push_back(std::move(v));
  }
  std::vector<SchemaViolation> out = leaves.empty() ? summaries : leaves;
  std::vector<SchemaViolation> extra;
  for (auto it = out.begin(); it != out.end();) {
    const auto tokens = split_pointer(it->pointer);
    std::vector<const json*> at;
    subschemas(impl_->text, impl_->text, tokens, 0, at);
    const json* value = nullptr;
    try {
      value = &document.at(json::json_pointer(it->pointer));
    } catch (const std::exception&) {
    }
    // valijson names the first unknown member only; name each, and what is allowed instead.
    if (it->message.rfind("Object contains a property that could not be validated", 0) == 0 &&
        value && value->is_object()) {
      std::vector<std::string> allowed;
      for (const json* s : at)
        if (auto props = s->find("properties"); props != s->end() && props->is_object())
          for (auto& [k, sub] : props->items()) allowed.push_back(k);
      bool open = allowed.empty();
      for (const json* s : at)
        if (s->contains("patternProperties") ||
            (s->contains("additionalProperties") && !(*s)["additionalProperties"].is_boolean()))
          open = true;
      if (!open) {
        for (auto& [k, v] : value->items())
          if (std::find(allowed.begin(), allowed.end(), k) == allowed.end())
            extra.push_back({it->pointer + "/" + pointer_token(k),
                             "unknown member \"" + k + "\"" + did_you_mean(k, allowed) +
                                 "; allowed here: " + quoted_list(allowed)});
        it = out.erase(it);
        continue;
      }
    }
    it->message = explain(it->message, at, value);
    ++it;
  }
  out.insert(out.end(), extra.begin(), extra.end());
  return out;
}

}  // namespace cellvisor::server
