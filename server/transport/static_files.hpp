#pragma once
// The static mounts' files (the dashboard): pure path checks and reading, no sockets.
#include <filesystem>
#include <map>
#include <optional>
#include <string>

#include "server/transport/http_types.hpp"

namespace wikaf::app {

struct StaticMount {
  std::string prefix;          ///< ends with '/'
  std::filesystem::path root;  ///< canonical
  std::map<std::string, HttpResponse> generated;
};

/// The answer of a static mount for the decoded path (below its prefix), or nullopt if there is no
/// such file there: every segment a plain name (no "..", no hidden names, no backslashes or NULs),
/// index.html for a folder ending in '/', and the file, links followed, still under the root.
std::optional<HttpResponse> serve_static(const StaticMount& mount, const std::string& path);

/// The content type by the file's extension (application/octet-stream if unknown).
std::string content_type_of(const std::filesystem::path& file);

}  // namespace wikaf::app
