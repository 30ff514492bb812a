"""RERE: referring-expression representation enrichment (paper, ERGS).

``enrich(text, observation)`` -> ``EnrichResult`` (T_final, target segment
and mask, alignment scores, mu) or a clarification question. The pieces:
``parse`` (T_orig -> Query), ``describe_segments`` (visual attributes),
``align`` (A(T_orig, I) and the decision), ``describe`` (T_final and
questions), ``LiteralGrounder`` (a plain text -> segment matcher, the
baseline), ``VLMEnricher`` (an OpenAI-compatible VLM behind the same
``Enricher`` interface as the default ``RuleEnricher``).
"""

from edgs_jax.rere.align import Alignment, Weights, align
from edgs_jax.rere.attributes import SegmentAttributes, describe_segments
from edgs_jax.rere.calibrate import PerceptionModel, calibrate, default_model
from edgs_jax.rere.enrich import Enricher, Enrichment, EnrichResult, RuleEnricher, enrich, material_mu
from edgs_jax.rere.grounder import LiteralGrounder
from edgs_jax.rere.parse import Query, parse
from edgs_jax.rere.vlm import VLMEnricher

__all__ = [
    "Alignment",
    "EnrichResult",
    "Enricher",
    "Enrichment",
    "LiteralGrounder",
    "PerceptionModel",
    "Query",
    "RuleEnricher",
    "SegmentAttributes",
    "VLMEnricher",
    "Weights",
    "align",
    "calibrate",
    "default_model",
    "describe_segments",
    "enrich",
    "material_mu",
    "parse",
]
