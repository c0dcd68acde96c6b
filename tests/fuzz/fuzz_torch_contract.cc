// The TorchScript backbone contract (docs/backbones.md): what a module's forward returns, as a
// Dict[str, Tensor] (or anything else), checked and made a chunk prediction by
// internal::PredictionFromOutputs. The input decides the batch size and raster size, which keys
// are present and as what (a tensor of the contract's shape or another, of any dtype; a number),
// and the values (rotations from a quaternion, or raw numbers, NaN and infinities included).
#include <fuzzer/FuzzedDataProvider.h>

#include <torch/script.h>

#include "fuzz_common.h"
#include "torch/torch_support.h"

namespace {

using namespace g3ar;

torch::Tensor Values(FuzzedDataProvider& in, std::vector<int64_t> shape) {
  constexpr torch::Dtype kDtypes[] = {torch::kFloat32, torch::kFloat64, torch::kFloat16, torch::kBFloat16,
                                      torch::kInt64, torch::kBool};
  const torch::Dtype dtype = kDtypes[in.ConsumeIntegralInRange<size_t>(0, 5)];
  int64_t count = 1;
  for (int64_t& d : shape) count *= d;
  std::vector<float> values(static_cast<size_t>(count));
  const bool plain = in.ConsumeBool();  // plain: small finite numbers; else any float
  for (float& v : values) v = plain ? in.ConsumeIntegralInRange<int>(-8, 8) * 0.5f : in.ConsumeFloatingPoint<float>();
  return torch::from_blob(values.data(), shape, torch::kFloat32).clone().to(dtype);
}

// cam_from_world [S, 3, 4] from unit quaternions and translations: rotations the check accepts.
torch::Tensor Poses(FuzzedDataProvider& in, int64_t S, int64_t rows) {
  torch::Tensor poses = torch::zeros({S, rows, 4});
  for (int64_t s = 0; s < S; ++s) {
    Eigen::Quaterniond q(in.ConsumeFloatingPointInRange(-1.0, 1.0), in.ConsumeFloatingPointInRange(-1.0, 1.0),
                         in.ConsumeFloatingPointInRange(-1.0, 1.0), in.ConsumeFloatingPointInRange(-1.0, 1.0));
    if (q.norm() < 1e-3) q = Eigen::Quaterniond::Identity();
    const Eigen::Matrix3d R = q.normalized().toRotationMatrix();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) poses[s][r][c] = R(r, c);
      poses[s][r][3] = in.ConsumeFloatingPointInRange(-100.0, 100.0);
    }
    if (rows == 4) poses[s][3][3] = 1.0;
  }
  return poses;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzedDataProvider in(data, size);
  const int64_t S = in.ConsumeIntegralInRange<int64_t>(1, 3), H = in.ConsumeIntegralInRange<int64_t>(1, 5),
                W = in.ConsumeIntegralInRange<int64_t>(1, 5);
  ModelInputBatch batch;
  batch.count = static_cast<int>(S);
  batch.height = static_cast<int>(H);
  batch.width = static_cast<int>(W);
  Chunk chunk;
  chunk.chunk_id = 0;
  for (int64_t s = 0; s < S; ++s) {
    ModelInputLayout layout;
    layout.original_width = static_cast<int>(W * 4);
    layout.original_height = static_cast<int>(H * 4);
    layout.resized_width = layout.model_width = static_cast<int>(W);
    layout.resized_height = layout.model_height = static_cast<int>(H);
    batch.layouts.push_back(layout);
    chunk.members.push_back(static_cast<image_t>(s));
    chunk.core_images.push_back(static_cast<image_t>(s));
  }
  TorchScriptModelInfo info;
  info.name = "fuzz";
  info.confidence_kind = static_cast<ConfidenceKind>(in.ConsumeIntegralInRange<int>(0, 2));

  struct Key {
    const char* name;
    std::vector<std::vector<int64_t>> shapes;  // the contract's
  };
  const Key keys[] = {{"cam_from_world", {{S, 3, 4}, {S, 4, 4}}},
                      {"intrinsics", {{S, 3, 3}}},
                      {"depth", {{S, H, W}, {S, H, W, 1}}},
                      {"confidence", {{S, H, W}, {S, H, W, 1}}},
                      {"points", {{S, H, W, 3}}}};
  c10::impl::GenericDict outputs(c10::StringType::get(), c10::AnyType::get());
  for (const Key& key : keys) {
    switch (in.ConsumeIntegralInRange<int>(0, 4)) {
      case 0:  // absent
        break;
      case 1:  // not a tensor
        outputs.insert(key.name, c10::IValue(in.ConsumeIntegral<int64_t>()));
        break;
      case 2: {  // a tensor of another shape
        std::vector<int64_t> shape(in.ConsumeIntegralInRange<size_t>(0, 4));
        for (int64_t& d : shape) d = in.ConsumeIntegralInRange<int64_t>(0, 4);
        outputs.insert(key.name, Values(in, shape));
        break;
      }
      default: {  // the contract's shape
        const std::vector<int64_t>& shape = key.shapes[in.ConsumeIntegralInRange<size_t>(0, key.shapes.size() - 1)];
        const bool pose = std::string(key.name) == "cam_from_world" && in.ConsumeBool();
        outputs.insert(key.name, pose ? Poses(in, S, shape[1]) : Values(in, shape));
      }
    }
  }
  const c10::IValue result = in.ConsumeBool() ? c10::IValue(outputs) : c10::IValue(torch::zeros({S}));
  g3ar::fuzz::ExpectCleanOutcome([&] { internal::PredictionFromOutputs(result, info, chunk, batch); });
  return 0;
}
