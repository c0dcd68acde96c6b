#include "g3ar/core/csv.h"

#include <fstream>
#include <sstream>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

std::string Trim(const std::string& text) {
  const size_t begin = text.find_first_not_of(" \t");
  if (begin == std::string::npos) return {};
  const size_t end = text.find_last_not_of(" \t");
  return text.substr(begin, end - begin + 1);
}

std::string QuoteIfNeeded(const std::string& cell) {
  if (cell.find_first_of(",\"\r\n") == std::string::npos) return cell;
  std::string quoted = "\"";
  for (char c : cell) {
    if (c == '"') quoted += '"';
    quoted += c;
  }
  return quoted + "\"";
}

}  // namespace

CsvTable ParseCsv(const std::string& text, const std::string& source_name) {
  std::vector<std::vector<std::string>> records;
  std::vector<size_t> record_lines;
  std::vector<std::string> record;
  std::string cell;
  bool in_quotes = false, cell_quoted = false, record_has_content = false;
  size_t line = 1, record_line = 1;
  size_t position = text.compare(0, 3, "\xEF\xBB\xBF") == 0 ? 3 : 0;

  const auto end_cell = [&]() {
    record.push_back(cell_quoted ? cell : Trim(cell));
    cell.clear();
    cell_quoted = false;
  };
  const auto end_record = [&]() {
    end_cell();
    if (record_has_content) {
      records.push_back(std::move(record));
      record_lines.push_back(record_line);
    }
    record.clear();
    record_has_content = false;
  };

  for (; position < text.size(); ++position) {
    const char c = text[position];
    if (in_quotes) {
      if (c == '"') {
        if (position + 1 < text.size() && text[position + 1] == '"') {
          cell += '"';
          ++position;
        } else {
          in_quotes = false;
        }
      } else {
        if (c == '\n') ++line;
        cell += c;
      }
      continue;
    }
    if (c == '"') {
      G3AR_CHECK_ARG(Trim(cell).empty(), "{} line {}: quote in the middle of an unquoted cell",
                     source_name, line);
      cell.clear();
      in_quotes = cell_quoted = record_has_content = true;
    } else if (c == ',') {
      record_has_content = true;
      end_cell();
    } else if (c == '\n' || c == '\r') {
      if (c == '\r' && position + 1 < text.size() && text[position + 1] == '\n') ++position;
      end_record();
      record_line = ++line;
    } else {
      if (c != ' ' && c != '\t') record_has_content = true;
      cell += c;
    }
  }
  G3AR_CHECK_ARG(!in_quotes, "{}: unterminated quoted cell starting on line {}", source_name,
                 record_line);
  end_record();

  CsvTable table;
  G3AR_CHECK_ARG(!records.empty(), "{} is empty (no header row)", source_name);
  table.header = std::move(records.front());
  for (size_t i = 1; i < records.size(); ++i) {
    G3AR_CHECK_ARG(records[i].size() == table.header.size(),
                   "{} line {}: {} cells, but the header has {}", source_name, record_lines[i],
                   records[i].size(), table.header.size());
    table.rows.push_back(std::move(records[i]));
    table.row_lines.push_back(record_lines[i]);
  }
  return table;
}

CsvTable ReadCsv(const std::filesystem::path& path) {
  std::ifstream stream(path, std::ios::binary);
  G3AR_CHECK_ARG(stream.good(), "cannot open CSV file {}", path.string());
  std::ostringstream buffer;
  buffer << stream.rdbuf();
  return ParseCsv(buffer.str(), path.string());
}

std::string FormatCsv(const std::vector<std::string>& header, const std::vector<std::vector<std::string>>& rows) {
  std::ostringstream stream;
  const auto write_row = [&](const std::vector<std::string>& row) {
    for (size_t i = 0; i < row.size(); ++i) stream << (i ? "," : "") << QuoteIfNeeded(row[i]);
    stream << '\n';
  };
  write_row(header);
  for (const auto& row : rows) {
    G3AR_CHECK_ARG(row.size() == header.size(), "CSV row has {} cells, header has {}", row.size(),
                   header.size());
    write_row(row);
  }
  return stream.str();
}

void WriteCsv(const std::filesystem::path& path, const std::vector<std::string>& header,
              const std::vector<std::vector<std::string>>& rows) {
  WriteFileAtomically(path, FormatCsv(header, rows));
}

}  // namespace g3ar
