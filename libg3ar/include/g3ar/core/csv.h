// Minimal RFC 4180 CSV reading and writing (quoted fields, "" escapes, CRLF, UTF-8 BOM), used for
// manifests and tabular outputs. Errors name the file and line.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace g3ar {

struct CsvTable {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;  // each row has header.size() cells
  std::vector<size_t> row_lines;               // 1-based line where each row starts
};

// Reads a CSV with a header row. Rows with a different number of cells are an error; blank
// lines are skipped; cells are trimmed of surrounding spaces unless quoted.
CsvTable ReadCsv(const std::filesystem::path& path);
CsvTable ParseCsv(const std::string& text, const std::string& source_name);
// The CSV text of `rows` under `header`, cells quoted where they need it; WriteCsv writes it
// atomically (core/atomic_file.h).
std::string FormatCsv(const std::vector<std::string>& header, const std::vector<std::vector<std::string>>& rows);
void WriteCsv(const std::filesystem::path& path, const std::vector<std::string>& header,
              const std::vector<std::vector<std::string>>& rows);

}  // namespace g3ar
