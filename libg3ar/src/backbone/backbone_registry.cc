#include "g3ar/backbone/backbone_registry.h"

#include <map>
#include <mutex>

#include "g3ar/core/error.h"

namespace g3ar {
namespace {

std::unique_ptr<Backbone> MakeClassical(const std::string& argument, const BackboneContext& context) {
  G3AR_CHECK_ARG(argument.empty(), "backbone 'classical' takes no argument, got 'classical:{}'", argument);
  return std::make_unique<ClassicalBackbone>(context.features, context.matcher, context.graph,
                                             context.options.classical);
}

std::mutex& RegistryMutex() {
  static std::mutex mutex;
  return mutex;
}

std::map<std::string, BackboneFactory>& Registry() {
  static std::map<std::string, BackboneFactory> registry = {{"classical", &MakeClassical}};
  return registry;
}

}  // namespace

std::string BackboneStageOptions::Kind() const { return spec.substr(0, spec.find(':')); }

std::string BackboneStageOptions::Argument() const {
  const size_t colon = spec.find(':');
  return colon == std::string::npos ? std::string() : spec.substr(colon + 1);
}

void BackboneStageOptions::Check() const {
  G3AR_CHECK_ARG(!spec.empty(), "backbone: the spec is empty (classical | simulated[:FAMILY] | torchscript:FILE | "
                                "python:MODULE.CLASS)");
  const std::string kind = Kind();
  G3AR_CHECK_ARG((kind != "torchscript" && kind != "python") || !Argument().empty(),
                 "backbone '{}' needs its argument ({}:{})", spec, kind, kind == "python" ? "MODULE.CLASS" : "FILE");
  G3AR_CHECK_ARG(num_workers == -1 || num_workers >= 1, "backbone.num_workers must be -1 or >= 1, got {}",
                 num_workers);
  G3AR_CHECK_ARG(rescue_anchors >= 1, "backbone.rescue_anchors must be >= 1, got {}", rescue_anchors);
  G3AR_CHECK_ARG(rescue_context >= 0, "backbone.rescue_context must be >= 0, got {}", rescue_context);
  G3AR_CHECK_ARG(rescue_min_component >= 1, "backbone.rescue_min_component must be >= 1, got {}",
                 rescue_min_component);
  classical.Check();
  scheduler.Check();
}

void RegisterBackbone(const std::string& kind, BackboneFactory factory) {
  G3AR_CHECK_ARG(!kind.empty() && kind.find(':') == std::string::npos, "backbone kind '{}' must be a word", kind);
  G3AR_CHECK_ARG(static_cast<bool>(factory), "backbone kind '{}': empty factory", kind);
  std::lock_guard<std::mutex> lock(RegistryMutex());
  Registry()[kind] = std::move(factory);
}

std::vector<std::string> RegisteredBackbones() {
  std::lock_guard<std::mutex> lock(RegistryMutex());
  std::vector<std::string> kinds;
  for (const auto& entry : Registry()) kinds.push_back(entry.first);
  return kinds;
}

namespace {

// The factory of `options.spec`; throws std::invalid_argument when its kind is not registered.
BackboneFactory FactoryFor(const BackboneStageOptions& options) {
  const std::string& spec = options.spec;
  const std::string kind = options.Kind();
  {
    std::lock_guard<std::mutex> lock(RegistryMutex());
    const auto it = Registry().find(kind);
    if (it != Registry().end()) return it->second;
  }
  std::string known;
  for (const std::string& name : RegisteredBackbones()) known += (known.empty() ? "" : " | ") + name;
  G3AR_CHECK_ARG(kind != "torchscript", "backbone '{}': this g3ar was built without libtorch (G3AR_WITH_TORCH)",
                 spec);
  G3AR_CHECK_ARG(kind != "python", "backbone '{}': Python backbones run from `python -m g3ar` or g3ar.Pipeline",
                 spec);
  G3AR_THROW_ARG("unknown backbone '{}' (known: {})", spec, known);
}

}  // namespace

void CheckBackboneSpec(const BackboneStageOptions& options) {
  options.Check();
  if (options.Kind() == "python") return;  // the classes come from the Python front door
  FactoryFor(options);
  if (options.Kind() == "torchscript") {
    const std::filesystem::path model = options.Argument();
    G3AR_CHECK_ARG(std::filesystem::is_regular_file(model), "backbone '{}': no TorchScript model file {}",
                   options.spec, model.string());
  }
}

std::vector<std::unique_ptr<Backbone>> MakeBackbones(const BackboneContext& context, size_t count) {
  const BackboneFactory factory = FactoryFor(context.options);
  std::vector<std::unique_ptr<Backbone>> backbones;
  for (size_t worker = 0; worker < count; ++worker) {
    BackboneContext for_worker = context;
    for_worker.worker = worker;
    backbones.push_back(factory(context.options.Argument(), for_worker));
  }
  return backbones;
}

}  // namespace g3ar
