"""Words for segments: the enriched expression T_final and clarification questions.

``describe(target, others, dims)`` names the target with the fewest
attributes that tell it apart from ``others``: the instance noun first
(dimension "instance"), then, greedily, whichever of colour ("color"),
material, shape and position removes the most remaining look-alikes (ties
go to the larger weight ``w_C, w_M, w_S, w_P``), until none is left. The
enriched expression T_final (``enrich_text``) is that description plus the
target's colour (its most salient attribute) and whatever the user said
that the description does not already carry, so T_final only adds to
T_orig.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from edgs_jax.rere import lexicon as lx
from edgs_jax.rere.align import POSITION_MARGIN, Weights
from edgs_jax.rere.attributes import SegmentAttributes
from edgs_jax.rere.parse import Query

ALL_DIMS = ("instance", "color", "shape", "material", "position")
_ORDINAL_WORDS = {0: "first", 1: "second", 2: "third", 3: "fourth", 4: "fifth"}
_POSITION_PHRASE = {(1, 1): "on the left", (1, -1): "on the right", (0, -1): "at the front", (0, 1): "at the back"}


def position_phrase(target: SegmentAttributes, others: list[SegmentAttributes]) -> str | None:
    """"on the left" etc. when the target leads every one of ``others`` on that side by POSITION_MARGIN;
    "in the middle" when it is nearer the table's centre line (y = 0) than each of them by that much."""
    if not others:
        return None
    best = None
    for (axis, sign), phrase in _POSITION_PHRASE.items():
        lead = min(sign * (target.centroid[axis] - o.centroid[axis]) for o in others)
        if lead >= POSITION_MARGIN and (best is None or lead > best[0]):
            best = (lead, phrase)
    if best is None:
        lead = min(abs(o.centroid[1]) - abs(target.centroid[1]) for o in others)
        if lead >= POSITION_MARGIN:
            best = (lead, "in the middle")
    return best[1] if best else None


def _noun(a: SegmentAttributes, model_entries: dict) -> str:
    return model_entries[a.instance].display


def _word(a: SegmentAttributes, dim: str) -> str | None:
    if dim == "color":
        return a.color
    if dim == "material":
        return lx.MATERIAL_ADJECTIVE.get(a.material)
    if dim == "shape":
        return a.shape
    return None


def _same(a: SegmentAttributes, b: SegmentAttributes, dim: str) -> bool:
    return _word(a, dim) == _word(b, dim)


def distinguishing(target, others, dims, weights: Weights = Weights()) -> dict:
    """Dimension -> word for the fewest attributes telling ``target`` apart from ``others``."""
    chosen: dict = {}
    left = list(others)
    if "instance" in dims:
        chosen["instance"] = True
        left = [o for o in left if o.instance == target.instance]
    order = sorted((d for d in ("color", "material", "shape", "position") if d in dims),
                   key=lambda d: -getattr(weights, d))
    while left:
        gains = {}
        for d in order:
            if d in chosen:
                continue
            if d == "position":
                phrase = position_phrase(target, left)
                gains[d] = (len(left) if phrase else 0, phrase)
            else:
                word = _word(target, d)
                gains[d] = (sum(not _same(target, o, d) for o in left) if word else 0, word)
        if not gains or max(g[0] for g in gains.values()) == 0:
            break
        d = max(order, key=lambda k: gains.get(k, (-1,))[0])
        chosen[d] = gains[d][1]
        if d == "position":
            left = []
        else:
            left = [o for o in left if _same(target, o, d)]
    return chosen


def phrase(target: SegmentAttributes, words: dict, entries: dict, article: str = "the") -> str:
    """Noun phrase "the red ceramic round mug on the left" from dimension -> word."""
    parts = [article]
    for d in ("color", "material", "shape"):
        if words.get(d):
            parts.append(words[d])
    parts.append(_noun(target, entries) if words.get("instance") else "object")
    if words.get("position"):
        parts.append(words["position"])
    return " ".join(parts)


def describe(target, others, entries, dims=ALL_DIMS, weights: Weights = Weights()) -> str:
    """The shortest distinguishing phrase of ``target`` among ``others``."""
    return phrase(target, distinguishing(target, others, dims, weights), entries)


def enrich_text(q: Query, target, attrs, entries, dims=ALL_DIMS, weights: Weights = Weights()) -> str:
    """T_final: the distinguishing description, the target's colour, and the user's own attribute words."""
    if not dims:
        return q.text
    others = [a for a in attrs if a.index != target.index]
    words = distinguishing(target, others, dims, weights)
    if "color" in dims:
        words["color"] = target.color
    said = {"color": sorted(q.colors), "shape": sorted(q.shapes),
            "material": sorted(lx.MATERIAL_ADJECTIVE.get(m, m) for m in q.materials)}
    for d, values in said.items():
        if values and not words.get(d):
            words[d] = " ".join(values)
    text = phrase(target, words, entries)
    if q.objects is not None and "instance" not in dims and q.noun:
        text = text.replace(" object", f" {q.noun}")
    if not words.get("position"):
        extra = [_POSITION_PHRASE[p] for p in q.positions if p in _POSITION_PHRASE]
        if q.centre:
            extra.append("in the middle")
        if q.ordinal is not None:  # carried as said; a literal reader may not use it
            index, axis, sign = q.ordinal
            side = {(1, 1): "left", (1, -1): "right", (0, -1): "front", (0, 1): "back"}[(axis, sign)]
            extra.append(f"({_ORDINAL_WORDS.get(index, 'last')} from the {side})")
        text = " ".join([text, *dict.fromkeys(extra)])
    return text


def question(status: str, q: Query, attrs, choices, entries, weights: Weights = Weights()) -> str:
    """The clarification question for an ambiguous, unmatched or contradicted request."""
    if not attrs:
        return "I can't see any objects on the table. Could you put the object there?"
    if status == "ambiguous" and len(choices) >= 2:
        named = [as_asked(attrs[i], q) for i in choices]
        options = [describe(a, [b for b in named if b is not a], entries, weights=weights) for a in named]
        return f"Which one do you mean: {_or(options)}?"
    if status == "contradiction" and choices:
        target = attrs[choices[0]]  # named with the colour it shows: what was said did not fit it
        words = {**distinguishing(target, [a for a in attrs if a.index != target.index], ALL_DIMS, weights),
                 "color": target.color}
        return f"Do you mean {phrase(target, words, entries)}?"
    asked = f"'{' '.join(q.unknown)}'" if q.unknown and q.objects is None else f"'{q.text.strip()}'"
    nearest = [i for i in np.argsort([-_similarity(a, q) for a in attrs])[:3]]
    seen = [describe(attrs[i], [a for a in attrs if a.index != i], entries, weights=weights) for i in nearest]
    return f"I can't find {asked} on the table. I can see {_or(seen, 'and')}. Which one do you mean?"


def as_asked(a: SegmentAttributes, q: Query) -> SegmentAttributes:
    """``a`` named as the object the request asked for when it may be one but looks more like another
    (a sliver of a plum seen past a bottle reads as a bottle): a question offers what was asked for."""
    if not q.objects or a.instance in q.objects:
        return a
    name = max(q.objects, key=lambda n: a.instance_probs.get(n, 0.0) * q.objects[n])
    if a.instance_probs.get(name, 0.0) <= 0.0:
        return a
    probs = dict(a.instance_probs)
    probs[name], probs[a.instance] = probs[a.instance], probs[name]  # the asked-for name on top
    return dataclasses.replace(a, instance_probs=probs)


def _similarity(a: SegmentAttributes, q: Query) -> float:
    score = a.instance_probs.get(a.instance, 0.0) * 1e-3
    if q.objects:
        score += sum(a.instance_probs.get(n, 0.0) for n in q.objects)
    if q.colors:
        score += sum(a.color_probs.get(c, 0.0) for c in q.colors)
    return score


def _or(options: list[str], word: str = "or") -> str:
    if len(options) == 1:
        return options[0]
    return ", ".join(options[:-1]) + f" {word} " + options[-1]
