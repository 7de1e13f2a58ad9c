// JSON Schema (draft 7) validation with located errors, on valijson.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace cellvisor::server {

struct SchemaViolation {
  std::string pointer;  // where in the document
  std::string message;
};

class JsonSchema {
 public:
  // Throws std::invalid_argument if the schema itself is not a valid schema.
  explicit JsonSchema(const nlohmann::json& schema);
  ~JsonSchema();
  JsonSchema(JsonSchema&&) noexcept;
  JsonSchema& operator=(JsonSchema&&) noexcept;

  // Every violation, most specific first; empty when the document is valid.
  std::vector<SchemaViolation> validate(const nlohmann::json& document) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cellvisor::server
