"""A literal referring-expression grounder: text -> one segment, never a question.

This stands where the paper puts a text-conditioned segmenter (Grounded-SAM,
SEEM, Florence-2) to compare captions with and without RERE: it reads a
caption literally (``parse(..., literal=True)``: object names, their
synonyms and category words, colour, shape, material and position words; no
functional descriptions, ordinals or relations), scores every segment with
the same per-dimension compatibilities as the aligner, restricted to
``dims``, and returns the best. Near ties (within ``TIE`` of the best,
relative: recognition noise, not evidence) are broken at random, seeded by
``seed`` and the caption, so the same caption on the same segments always
gets the same guess: it guesses, it does not ask. ``dims=("instance",)`` is
the category-only matcher.
"""

from __future__ import annotations

import zlib

import numpy as np

from edgs_jax.rere.align import CANDIDATE_RATIO, POSITION_MARGIN, Weights, combine, dimension_scores
from edgs_jax.rere.attributes import SegmentAttributes
from edgs_jax.rere.describe import ALL_DIMS
from edgs_jax.rere.parse import parse

TIE = 0.02


class LiteralGrounder:
    """Picks the best-scoring segment for a caption (see the module docstring)."""

    def __init__(self, entries, dims=ALL_DIMS, weights: Weights = Weights(), seed: int = 0):
        self.entries = tuple(entries)
        self.by_name = {e.name: e for e in self.entries}
        self.dims = tuple(dims)
        self.weights = weights
        self.seed = seed

    def scores(self, text: str, attrs: list[SegmentAttributes]) -> np.ndarray:
        """(n,) literal alignment of every segment with ``text``, comparatives applied as a bonus."""
        q = parse(text, self.entries, literal=True)
        scores = combine(dimension_scores(q, attrs, self.by_name, self.dims), len(attrs), self.weights)
        if "position" in self.dims and (q.positions or q.centre) and len(attrs) > 1:
            top = [i for i in range(len(attrs)) if scores[i] >= CANDIDATE_RATIO * scores.max()]
            for axis, sign in q.positions:
                lead = max(top, key=lambda i: sign * attrs[i].centroid[axis])
                ahead = all(sign * (attrs[lead].centroid[axis] - attrs[i].centroid[axis]) >= POSITION_MARGIN
                            for i in top if i != lead)
                if ahead:
                    scores = scores.copy()
                    scores[lead] *= 1.5
            if q.centre:
                mid = min(top, key=lambda i: abs(attrs[i].centroid[1]))
                scores = scores.copy()
                scores[mid] *= 1.5
        return scores

    def ground(self, text: str, attrs: list[SegmentAttributes]) -> int | None:
        """Index of the chosen segment (None when there are no segments)."""
        if not attrs:
            return None
        s = self.scores(text, attrs)
        best = np.flatnonzero(s >= s.max() * (1.0 - TIE))
        rng = np.random.default_rng([self.seed, zlib.crc32(text.encode("utf-8")), len(attrs)])
        return int(best[rng.integers(len(best))])
