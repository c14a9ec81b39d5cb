#pragma once
// The layer table of docs/architecture.md, read as data, and the check of every #include of the
// tree against it. The table's rows:
//   | `folder/` | `target` | may include: folders, comma separated, or - | third-party: names or - |
// A file belongs to the longest folder of the table that is a prefix of its path; it may include
// its own folder, the folders its row names, and the standard and POSIX headers. A third-party
// header (by the prefixes in kThirdParty) is allowed only where the row names its library.
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace wikaf::layers {

struct Layer {
  std::string folder;                    ///< "server/app/"
  std::vector<std::string> may_include;  ///< folders ("engine/", ...)
  std::vector<std::string> third_party;  ///< library names ("SQLite", ...)
};

/// The rows of the first markdown table after the heading line `heading` ("## Layers"); a row is
/// one whose first cell is a backquoted folder. Empty if there is none.
std::vector<Layer> parse_layer_table(const std::string& markdown, const std::string& heading);

/// The third-party library a header belongs to ("" for the standard library, POSIX or unknown).
std::string third_party_library(const std::string& angle_include);

struct Violation {
  std::string file;  ///< the including file, relative to the tree
  int line = 0;
  std::string include;  ///< what it includes
  std::string why;
};

/// Checks one file's text. files outside every layer are not checked.
std::vector<Violation> check_file(const std::vector<Layer>& table, const std::string& path, const std::string& text);

}  // namespace wikaf::layers
