"""The options' properties carry their C++ members' header comments (bindings/field_docs.py)."""
import importlib.util
import pydoc
from pathlib import Path

import g3ar

FIELD_DOCS_SCRIPT = Path(__file__).resolve().parents[2] / "bindings" / "field_docs.py"


def property_names(cls):
    return [name for name in dir(cls) if not name.startswith("_") and isinstance(getattr(cls, name), property)]


def test_verification_options_fields_have_header_comments():
    cls = g3ar.VerificationOptions
    # libg3ar/include/g3ar/graph/verification.h
    assert "MAGSAC threshold" in cls.max_epipolar_error.__doc__
    assert "coverage grid" in cls.grid_size.__doc__
    assert "tentative matches" in cls.min_matches.__doc__
    text = pydoc.render_doc(cls, renderer=pydoc.plaintext)
    assert "pixels of the original image (MAGSAC threshold)" in text
    assert "grid_size x grid_size cells per image" in text


def test_inherited_fields_have_the_base_class_comments():
    # ChunkingStageOptions derives from ChunkerOptions (libg3ar/include/g3ar/chunking/chunker.h).
    cls = g3ar.ChunkingStageOptions
    assert "b_p" in cls.partition_budget.__doc__
    assert "b_c" in cls.chunk_budget.__doc__
    assert "b_p" in pydoc.render_doc(cls, renderer=pydoc.plaintext)


def test_documented_properties_still_behave_like_dataclass_fields():
    options = g3ar.VerificationOptions(grid_size=5, min_weight=12.5)
    assert options.grid_size == 5 and options.min_weight == 12.5
    options.grid_size = 7
    assert options.todict()["grid_size"] == 7
    assert "grid_size=7" in repr(options)
    assert g3ar.VerificationOptions(**options.todict()) == options


def test_most_option_fields_have_a_docstring():
    classes = [getattr(g3ar, name) for name in dir(g3ar) if name.endswith("Options")]
    classes = [cls for cls in classes if isinstance(cls, type)]
    assert len(classes) >= 20
    total, missing = 0, []
    for cls in classes:
        for name in property_names(cls):
            total += 1
            if not (getattr(cls, name).__doc__ or "").strip():
                missing.append(f"{cls.__name__}.{name}")
    print(f"{len(missing)} of {total} option fields without a docstring:", *missing, sep="\n  ")
    assert total >= 150
    assert len(missing) <= 0.1 * total, missing


def test_generator_reads_each_member_shape():
    spec = importlib.util.spec_from_file_location("field_docs", FIELD_DOCS_SCRIPT)
    field_docs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(field_docs)
    header = """
namespace g3ar {
enum class Mode { kA, kB };  // not a class
struct BaseOptions {
  int base = 7;  // from the base
};
struct DemoOptions : public BaseOptions {
  // Above, line one;
  // line two.
  std::optional<double> min_weight;
  int width = 0, height = 0;  // image size "in pixels"
  double ratio = 0.8;  // trailing
                       // and its aligned continuation
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  // parentheses in the default
  std::vector<int> sizes{1, 2};  // braces in the default
  std::function<void(int)> callback = [](int a) { int inside = a; };  // a lambda
  // A method, not a field.
  int Area() const { int local = width * height; return local; }
  static constexpr int kMax = 3;  // static: not a field
  using Callback = std::function<void()>;
  BaseOptions nested;  // nested options

 private:
  int hidden_ = 0;  // private: not bound
};
}  // namespace g3ar
"""
    parsed = {c.name: c for c in field_docs.HeaderParser(field_docs.tokenize(header), "demo.h").parse()}
    assert set(parsed) == {"BaseOptions", "DemoOptions"}
    demo = parsed["DemoOptions"]
    assert demo.bases == ["BaseOptions"]
    assert demo.docs == {
        "min_weight": "Above, line one; line two.",
        "width": 'image size "in pixels"',
        "height": 'image size "in pixels"',
        "ratio": "trailing and its aligned continuation",
        "origin": "parentheses in the default",
        "sizes": "braces in the default",
        "callback": "a lambda",
        "nested": "nested options",
    }
    rendered = field_docs.render(list(parsed.values()))
    assert '{"DemoOptions", "width", "image size \\"in pixels\\""},' in rendered
    assert '{"DemoOptions", "BaseOptions"},' in rendered
