#include <algorithm>
#include <random>
#include <vector>

#include <catch2/catch.hpp>

#include "g3ar/core/union_find.h"

using namespace g3ar;
using Catch::Matchers::Contains;

namespace {

std::vector<uint32_t> FindAll(UnionFind& sets) {
  std::vector<uint32_t> found;
  for (uint32_t x = 0; x < sets.Size(); ++x) found.push_back(sets.Find(x));
  return found;
}

}  // namespace

TEST_CASE("UnionFind: components after a sequence of unions, Union says whether it joined two") {
  UnionFind sets(8);
  REQUIRE(sets.Size() == 8);
  REQUIRE(FindAll(sets) == std::vector<uint32_t>{0, 1, 2, 3, 4, 5, 6, 7});
  REQUIRE(sets.Union(0, 1));
  REQUIRE(sets.Union(3, 2));
  REQUIRE(sets.Union(1, 3));
  REQUIRE(sets.Union(6, 5));
  REQUIRE_FALSE(sets.Union(0, 3));  // joined through 1
  REQUIRE_FALSE(sets.Union(2, 1));
  REQUIRE_FALSE(sets.Union(4, 4));
  REQUIRE(FindAll(sets) == std::vector<uint32_t>{0, 0, 0, 0, 4, 5, 5, 7});
  REQUIRE(sets.Size() == 8);
}

TEST_CASE("UnionFind: Find is the smallest element of the set, whatever the order of the unions") {
  UnionFind sets(8);
  // {5, 6, 7} is the larger set, so its root stays the tree root when 2 joins it.
  REQUIRE(sets.Union(5, 6));
  REQUIRE(sets.Union(6, 7));
  REQUIRE(sets.Union(7, 2));
  REQUIRE(FindAll(sets) == std::vector<uint32_t>{0, 1, 2, 3, 4, 2, 2, 2});
  REQUIRE(sets.Union(1, 0));
  REQUIRE(sets.Union(1, 6));
  REQUIRE(FindAll(sets) == std::vector<uint32_t>{0, 0, 0, 3, 4, 0, 0, 0});
}

TEST_CASE("UnionFind: path compression keeps Find results (random unions vs. a label reference)") {
  constexpr uint32_t n = 200;
  std::mt19937_64 rng(7);
  std::uniform_int_distribution<uint32_t> element(0, n - 1);
  UnionFind sets(n);
  std::vector<uint32_t> label(n);  // reference: the smallest element of each set, relabelled
  for (uint32_t x = 0; x < n; ++x) label[x] = x;
  size_t joined = 0;
  for (int k = 0; k < 150; ++k) {
    const uint32_t a = element(rng), b = element(rng);
    const bool separate = label[a] != label[b];
    REQUIRE(sets.Union(a, b) == separate);
    if (!separate) continue;
    ++joined;
    const uint32_t keep = std::min(label[a], label[b]), drop = std::max(label[a], label[b]);
    for (uint32_t& l : label) {
      if (l == drop) l = keep;
    }
  }
  REQUIRE(joined > 50);
  // The first sweep compresses paths; the second must find the same.
  REQUIRE(FindAll(sets) == label);
  REQUIRE(FindAll(sets) == label);
  for (uint32_t x = n; x-- > 0;) REQUIRE(sets.Find(x) == label[x]);
}

TEST_CASE("UnionFind: Add grows it one singleton at a time") {
  UnionFind sets;
  REQUIRE(sets.Size() == 0);
  REQUIRE(sets.Add() == 0);
  REQUIRE(sets.Add() == 1);
  REQUIRE(sets.Add() == 2);
  REQUIRE(sets.Union(2, 0));
  REQUIRE(sets.Add() == 3);
  REQUIRE(sets.Size() == 4);
  REQUIRE(FindAll(sets) == std::vector<uint32_t>{0, 1, 0, 3});
}

TEST_CASE("UnionFind: elements out of range are rejected, naming the element") {
  UnionFind sets(3);
  REQUIRE_THROWS_AS(sets.Find(3), std::invalid_argument);
  REQUIRE_THROWS_AS(sets.Union(0, 3), std::invalid_argument);
  REQUIRE_THROWS_AS(sets.Union(7, 0), std::invalid_argument);
  REQUIRE_THROWS_WITH(sets.Find(5), Contains("element 5 out of range (3 elements)"));
  REQUIRE_THROWS_AS(UnionFind().Find(0), std::invalid_argument);
  // A rejected union changes nothing.
  REQUIRE(FindAll(sets) == std::vector<uint32_t>{0, 1, 2});
}
