#pragma once
// What a decoder reports about the first thing wrong with a document (server/codec/validation.hpp).
#include <string>

namespace wikaf::app {

struct DecodeError {
  std::string field;          ///< JSON path of the offending value ("" for the document)
  std::string message;        ///< what is wrong
  bool out_of_range = false;  ///< well-formed but out of range (HTTP 422) rather than malformed (400)
  std::string text() const { return field.empty() ? message : field + ": " + message; }
};

}  // namespace wikaf::app
