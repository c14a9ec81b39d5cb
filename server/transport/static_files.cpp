#include "server/transport/static_files.hpp"

#include <algorithm>
#include <cctype>
#include <fstream>
#include <sstream>

namespace wikaf::app {

std::string content_type_of(const std::filesystem::path& file) {
  static const std::map<std::string, std::string> types = {{".html", "text/html; charset=utf-8"},
                                                           {".js", "text/javascript; charset=utf-8"},
                                                           {".mjs", "text/javascript; charset=utf-8"},
                                                           {".css", "text/css; charset=utf-8"},
                                                           {".json", "application/json"},
                                                           {".map", "application/json"},
                                                           {".svg", "image/svg+xml"},
                                                           {".png", "image/png"},
                                                           {".ico", "image/x-icon"},
                                                           {".txt", "text/plain; charset=utf-8"},
                                                           {".woff2", "font/woff2"}};
  std::string ext = file.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  auto it = types.find(ext);
  return it == types.end() ? "application/octet-stream" : it->second;
}

std::optional<HttpResponse> serve_static(const StaticMount& m, const std::string& path) {
  std::string rel = path.substr(m.prefix.size());
  if (auto g = m.generated.find(rel); g != m.generated.end()) return g->second;
  std::size_t start = 0;
  while (start <= rel.size()) {
    const std::size_t end = std::min(rel.find('/', start), rel.size());
    const std::string seg = rel.substr(start, end - start);
    if (!seg.empty() && (seg[0] == '.' || seg.find('\\') != std::string::npos || seg.find('\0') != std::string::npos))
      return std::nullopt;
    start = end + 1;
  }
  std::error_code ec;
  std::filesystem::path file = m.root / rel;
  if (std::filesystem::is_directory(file, ec)) {
    if (!rel.empty() && rel.back() != '/') return std::nullopt;
    file /= "index.html";
  }
  file = std::filesystem::canonical(file, ec);  // follows links: must still lie under the root
  if (ec || !std::filesystem::is_regular_file(file, ec)) return std::nullopt;
  const std::string f = file.string(), root = m.root.string();
  if (f.size() <= root.size() || f.compare(0, root.size(), root) != 0 || f[root.size()] != '/') return std::nullopt;
  std::ifstream in(file, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream body;
  body << in.rdbuf();
  HttpResponse res{200, content_type_of(file), body.str(), {}};
  res.headers.emplace_back("Cache-Control", "no-cache");
  res.headers.emplace_back("X-Content-Type-Options", "nosniff");
  return res;
}

}  // namespace wikaf::app
