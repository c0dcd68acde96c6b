// Precondition checks that throw with a message naming the bad value and where it was found.
// std::invalid_argument is for bad input (Python: ValueError), std::runtime_error for failures
// of I/O or computation (Python: RuntimeError).
#pragma once

#include <stdexcept>
#include <string>

#include <fmt/format.h>

namespace g3ar::internal {

[[noreturn]] inline void ThrowInvalidArgument(const char* file, int line, const std::string& what) {
  throw std::invalid_argument(fmt::format("{} [{}:{}]", what, file, line));
}

[[noreturn]] inline void ThrowRuntimeError(const char* file, int line, const std::string& what) {
  throw std::runtime_error(fmt::format("{} [{}:{}]", what, file, line));
}

inline const char* BaseName(const char* path) {
  const char* base = path;
  for (const char* p = path; *p != '\0'; ++p) {
    if (*p == '/' || *p == '\\') base = p + 1;
  }
  return base;
}

}  // namespace g3ar::internal

// G3AR_CHECK_ARG(cond, "format {}", args...): throws std::invalid_argument when cond is false.
#define G3AR_CHECK_ARG(cond, ...)                                                             \
  do {                                                                                        \
    if (!(cond)) {                                                                            \
      ::g3ar::internal::ThrowInvalidArgument(::g3ar::internal::BaseName(__FILE__), __LINE__, \
                                             ::fmt::format(__VA_ARGS__));                     \
    }                                                                                         \
  } while (false)

// G3AR_THROW_ARG("format {}", args...): throws std::invalid_argument (a check that already failed).
#define G3AR_THROW_ARG(...)                                                                 \
  ::g3ar::internal::ThrowInvalidArgument(::g3ar::internal::BaseName(__FILE__), __LINE__, \
                                         ::fmt::format(__VA_ARGS__))

// G3AR_THROW_RUNTIME("format {}", args...): throws std::runtime_error.
#define G3AR_THROW_RUNTIME(...)                                                          \
  ::g3ar::internal::ThrowRuntimeError(::g3ar::internal::BaseName(__FILE__), __LINE__, \
                                      ::fmt::format(__VA_ARGS__))
