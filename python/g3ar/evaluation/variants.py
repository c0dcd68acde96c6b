"""The compared strategies and ablations, as option overrides on one base configuration.

Every variant keeps the backbone and the chunk budget (b_c = 95 members; b_p = 75 cores for the
graph chunker, 35 shared images between consecutive windows for the baselines), so only the
strategy differs, as in the paper's controlled comparison. ``shares`` names the variant whose
workspace stages this one can reuse (identical inputs and options up to that stage).
"""
from dataclasses import dataclass, field
from typing import Dict, Optional, Tuple


@dataclass(frozen=True)
class Variant:
    name: str             # row label
    key: str              # workspace folder name
    groups: Tuple[str, ...]  # the tables it appears in
    overrides: Dict = field(default_factory=dict)  # PipelineOptions.mergefrom() dict
    shares: Optional[str] = None  # key of the variant whose stages it starts from
    note: str = ""


_BASELINE = {"backbone": {"rescue": False}, "merge": {"topology": "chunk_chain"}}

VARIANTS = [
    Variant("G3AR (graph chunks + MST)", "g3ar",
            ("comparison", "topology", "global", "candidates", "temporal_order")),
    Variant("VGGT-Long style (sequential chunks, chain)", "vggt_long", ("comparison",),
            {"chunking": {"method": "sequential"}, **_BASELINE},
            note="windows of 95 over image order, 35 shared, each aligned to the previous; no loop closure"),
    Variant("MERG3R style (similarity order, chain)", "merg3r", ("comparison",),
            {"chunking": {"method": "similarity"}, **_BASELINE},
            note="windows of 95 over a greedy Hamiltonian path by VLAD similarity, each aligned to the previous"),
    Variant("Temporal chain", "topology_temporal", ("topology",),
            {"merge": {"topology": "temporal_chain"}}, shares="g3ar"),
    Variant("Similarity Hamiltonian path", "topology_similarity", ("topology",),
            {"merge": {"topology": "similarity_path"}}, shares="g3ar"),
    Variant("G3AR without the global refinement (the merge alone)", "g3ar_merge_only", ("global",),
            {"merge": {"refine": {"mode": "none"}}}, shares="g3ar",
            note="the chunks composed along the tree, as the paper's Ours"),
    Variant("G3AR + Levenberg-Marquardt (pose graph)", "g3ar_lm", ("global",),
            {"merge": {"assembler": {"pose_graph": {"enabled": True}}, "refine": {"mode": "none"}}}, shares="g3ar",
            note="the paper's Ours + LM: a Sim(3) pose graph over every chunk alignment, no bundle adjustment"),
    Variant("Temporal edges only", "edges_temporal", ("candidates",),
            {"retrieval": {"method": "none"}, "graph": {"propagation": False}}, shares="g3ar"),
    Variant("Temporal + retrieval edges", "edges_retrieval", ("candidates",),
            {"graph": {"propagation": False}}, shares="g3ar"),
    Variant("Retrieval + propagation (no temporal)", "no_temporal", ("temporal_order",),
            {"graph": {"temporal_window": 0}}, shares="g3ar"),
    Variant("Wide retrieval + propagation (no temporal)", "no_temporal_wide", ("temporal_order",),
            {"graph": {"temporal_window": 0, "retrieval": {"k": 300, "keep": 40, "ratio": 10}}}, shares="g3ar"),
]

BY_KEY = {variant.key: variant for variant in VARIANTS}

# How each table's reference row (G3AR) is labelled there.
GROUP_TITLES = {
    "comparison": "Strategies on the same backbone and chunk budget",
    "topology": "Alignment topology on identical chunks",
    "global": "Global optimisation",
    "candidates": "Candidate edges for chunk selection",
    "temporal_order": "Temporal-order removal",
}
GROUP_LABELS = {
    "topology": "Maximum spanning tree",
    "global": "G3AR + bundle adjustment (the global refinement, on by default)",
    "candidates": "Temporal + retrieval + propagation edges",
    "temporal_order": "Temporal + retrieval + propagation",
}
