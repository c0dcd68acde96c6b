"""A Python backbone for the tests that run ``python:tiny_backbone.TinySimulated`` (test_pipeline,
test_distributed: the Ray workers import it by name, as a user's workers import theirs)."""
import g3ar


class TinySimulated(g3ar.Backbone):
    """A Python backbone (the simulator underneath): exercises python:MODULE.CLASS."""
    def __init__(self):
        super().__init__()
        survey = g3ar.synth.make_scene("tiny", seed=1)
        self.inner = g3ar.synth.simulated_backbone(survey, "pi3")
        self.calls = 0

    def name(self):
        return "python-simulated"

    def predict(self, images, chunk):
        self.calls += 1
        return self.inner.predict(images, chunk)
