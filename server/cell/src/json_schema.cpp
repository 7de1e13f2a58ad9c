#include <cellvisor/server/diagnostic.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <stdexcept>
#include <valijson/adapters/nlohmann_json_adapter.hpp>
#include <valijson/schema.hpp>
#include <valijson/schema_parser.hpp>
#include <valijson/validation_results.hpp>
#include <valijson/validator.hpp>

namespace cellvisor::server {

struct JsonSchema::Impl {
  valijson::Schema schema;
};

JsonSchema::JsonSchema(const nlohmann::json& schema) : impl_(std::make_unique<Impl>()) {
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
  return leaves.empty() ? summaries : leaves;
}

}  // namespace cellvisor::server
