// Disjoint sets of the elements 0 .. Size() - 1 (union by size, path halving): the components of
// track observations (features/tracks.cc) and of a chunk spanning forest
// (merge/chunk_graph.cc). Find gives the smallest element of a set, whatever the union order.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <numeric>
#include <utility>
#include <vector>

#include "g3ar/core/error.h"

namespace g3ar {

class UnionFind {
 public:
  explicit UnionFind(size_t size = 0) {
    G3AR_CHECK_ARG(size <= kMaxSize, "union-find of {} elements: at most {}", size, kMaxSize);
    parent_.resize(size);
    std::iota(parent_.begin(), parent_.end(), 0u);
    set_size_.assign(size, 1);
    smallest_ = parent_;
  }

  // Adds an element in a set of its own and returns it (the previous Size()).
  uint32_t Add() {
    G3AR_CHECK_ARG(parent_.size() < kMaxSize, "union-find is full ({} elements)", parent_.size());
    const auto element = static_cast<uint32_t>(parent_.size());
    parent_.push_back(element);
    set_size_.push_back(1);
    smallest_.push_back(element);
    return element;
  }

  size_t Size() const { return parent_.size(); }

  // The smallest element of x's set, not the root of its tree: tracks.cc orders its tracks by
  // it, so the output does not depend on which root union by size keeps.
  uint32_t Find(uint32_t x) {
    CheckElement(x);
    return smallest_[Root(x)];
  }

  // Joins the sets of a and b; false when they are one set already.
  bool Union(uint32_t a, uint32_t b) {
    CheckElement(a);
    CheckElement(b);
    a = Root(a);
    b = Root(b);
    if (a == b) return false;
    if (set_size_[a] < set_size_[b]) std::swap(a, b);
    parent_[b] = a;
    set_size_[a] += set_size_[b];
    smallest_[a] = std::min(smallest_[a], smallest_[b]);
    return true;
  }

 private:
  static constexpr size_t kMaxSize = std::numeric_limits<uint32_t>::max();

  void CheckElement(uint32_t x) const {
    G3AR_CHECK_ARG(x < parent_.size(), "union-find element {} out of range ({} elements)", x,
                   parent_.size());
  }

  uint32_t Root(uint32_t x) {
    while (parent_[x] != x) x = parent_[x] = parent_[parent_[x]];
    return x;
  }

  std::vector<uint32_t> parent_;
  std::vector<uint32_t> set_size_;  // of the set, at its root
  std::vector<uint32_t> smallest_;  // of the set, at its root
};

}  // namespace g3ar
