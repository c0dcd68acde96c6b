// A learned global descriptor from a TorchScript file (docs/backbones.md, "Learned matching and
// retrieval"), behind the Retriever interface. Built with G3AR_WITH_TORCH only.
// Module: attributes g3ar_contract (1), g3ar_name, g3ar_image_size (int: the longer side);
// forward(image: Tensor[1, 3, H, W] in [0, 1]) -> Tensor[D] or [1, D]; cosine similarity.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "g3ar/retrieval/retriever.h"

namespace g3ar {

class TorchScriptRetriever : public Retriever {
 public:
  explicit TorchScriptRetriever(const std::filesystem::path& model_path, const std::string& device = "cpu",
                                bool standardize_per_flight = true);
  ~TorchScriptRetriever() override;
  std::vector<std::vector<ScoredImage>> Retrieve(const ImageCollection& images, int top_k,
                                                 int exclude_temporal_window) const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace g3ar
