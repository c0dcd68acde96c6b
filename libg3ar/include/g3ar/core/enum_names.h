// Parsing enums from the names their *Name() functions give, with one error format:
// "unknown <kind> 'x' (a | b | c)".
#pragma once

#include <array>
#include <string>

#include "g3ar/core/error.h"

namespace g3ar {

template <typename Enum, size_t N>
Enum EnumFromName(const std::string& name, const std::array<Enum, N>& values,
                  const char* (*to_name)(Enum), const char* kind) {
  std::string known;
  for (Enum value : values) {
    if (name == to_name(value)) return value;
    known += (known.empty() ? "" : " | ") + std::string(to_name(value));
  }
  G3AR_THROW_ARG("unknown {} '{}' ({})", kind, name, known);
}

}  // namespace g3ar
