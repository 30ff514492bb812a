"""A VLM enricher: an OpenAI-compatible chat completions endpoint behind the ``Enricher`` interface.

Off by default (``enrich`` uses the rule-based enricher); use it with
``enrich(text, obs, enricher=VLMEnricher(model=..., base_url=...))``.
One request per call: a system prompt, then the user's request, the
measured attributes of every segment as JSON, and the image as a PNG data
URL with each segment's id drawn at its centre (set-of-marks style). The
model must answer with one JSON object:

    {"target": <segment id or null>, "enriched": <T_final or null>,
     "question": <clarification question or null>, "choices": [<ids>]}

An answer naming a target gives T_final; no target needs a question. The
HTTP layer is a ``transport(url, headers, body, timeout) -> bytes``
callable (default: urllib), so tests replay recorded pairs without network.
"""

from __future__ import annotations

import base64
import json
import os
import re
import urllib.error
import urllib.request
from collections.abc import Callable

import cv2
import numpy as np

from edgs_jax.errors import ServiceError
from edgs_jax.perception.camera import Observation
from edgs_jax.rere.attributes import SegmentAttributes
from edgs_jax.rere.enrich import Enrichment

Transport = Callable[[str, dict, bytes, float], bytes]

SYSTEM_PROMPT = (
    "You help a robot find the object a person asks for on a table. You see a photo with numbered "
    "segments and a list of the segments' measured attributes (instance guess, colour, shape, material, "
    "region as seen by the person: left/right and front/back). Decide which single segment the request "
    "means. If exactly one fits, give its id as target and an enriched referring expression that names "
    "its category, colour, shape, material and position so that no other segment fits it. If several "
    "fit, or none, give target null and a short clarification question that names the choices, with "
    "their ids in choices. Answer with one JSON object with the keys target, enriched, question, choices."
)


def urllib_transport(url: str, headers: dict, body: bytes, timeout: float) -> bytes:
    """POSTs ``body`` to ``url`` with urllib; ServiceError on HTTP or connection failure."""
    request = urllib.request.Request(url, data=body, headers=headers, method="POST")
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            return response.read()
    except (urllib.error.URLError, TimeoutError) as err:
        raise ServiceError(f"VLM endpoint {url} failed: {err}") from err


def annotated_png(obs: Observation, segments: list[SegmentAttributes]) -> bytes:
    """PNG bytes of the RGB image with every segment's id drawn at its mask centroid."""
    image = np.ascontiguousarray(obs.rgb[..., ::-1])
    for s in segments:
        v, u = np.nonzero(s.mask)
        if len(u):
            org = (int(u.mean()) - 5, int(v.mean()) + 5)
            cv2.putText(image, str(s.index), org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(image, str(s.index), org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise ServiceError("could not encode the image as PNG")
    return png.tobytes()


def segment_table(segments: list[SegmentAttributes]) -> list[dict]:
    """The attributes sent to the model: coarse words and centimetre positions only."""
    return [{"id": s.index, "instance": s.instance, "color": s.color, "shape": s.shape, "material": s.material,
             "region": list(s.region), "position_cm": [round(100 * float(c)) for c in s.centroid[:2]]}
            for s in segments]


class VLMEnricher:
    """Enricher asking an OpenAI-compatible vision-language model (see the module docstring)."""

    def __init__(self, model: str = "gpt-4o-mini", base_url: str = "https://api.openai.com/v1",
                 api_key: str | None = None, transport: Transport | None = None, timeout: float = 60.0,
                 temperature: float = 0.0):
        self.model = model
        self.url = base_url.rstrip("/") + "/chat/completions"
        self.api_key = api_key if api_key is not None else os.environ.get("OPENAI_API_KEY", "")
        self.transport = transport or urllib_transport
        self.timeout = timeout
        self.temperature = temperature

    def build_request(self, text: str, obs: Observation, segments: list[SegmentAttributes]) -> dict:
        """The chat completions request body (a dict, JSON-serialisable)."""
        image = base64.b64encode(annotated_png(obs, segments)).decode("ascii")
        prompt = (f"Request: {json.dumps(text)}\nSegments: {json.dumps(segment_table(segments))}\n"
                  "Answer with the JSON object only.")
        return {
            "model": self.model,
            "temperature": self.temperature,
            "response_format": {"type": "json_object"},
            "messages": [
                {"role": "system", "content": SYSTEM_PROMPT},
                {"role": "user", "content": [
                    {"type": "text", "text": prompt},
                    {"type": "image_url", "image_url": {"url": f"data:image/png;base64,{image}"}},
                ]},
            ],
        }

    def parse_response(self, body: dict, segments: list[SegmentAttributes]) -> Enrichment:
        """The ``Enrichment`` in a chat completions response; ServiceError if it is malformed."""
        try:
            content = body["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError) as err:
            raise ServiceError(f"VLM response has no choices[0].message.content: {str(body)[:200]}") from err
        content = re.sub(r"^```(?:json)?\s*|\s*```$", "", content.strip())
        try:
            answer = json.loads(content)
        except json.JSONDecodeError as err:
            raise ServiceError(f"VLM answer is not JSON: {content[:200]!r}") from err
        ids = {s.index for s in segments}
        target = answer.get("target")
        choices = tuple(int(c) for c in answer.get("choices") or [] if isinstance(c, int) and c in ids)
        if target is not None:
            if not isinstance(target, int) or target not in ids:
                raise ServiceError(f"VLM chose segment {target!r}; valid segment ids: {sorted(ids)}")
            enriched = answer.get("enriched") or None
            if not isinstance(enriched, str):
                raise ServiceError("VLM named a target without an enriched expression")
            return Enrichment("unique", target, enriched, None, (target,))
        question = answer.get("question")
        if not isinstance(question, str) or not question.strip():
            raise ServiceError("VLM gave neither a target nor a clarification question")
        return Enrichment("ambiguous" if len(choices) > 1 else "unmatched", None, None, question, choices)

    def enrich(self, text: str, obs: Observation, segments: list[SegmentAttributes]) -> Enrichment:
        body = json.dumps(self.build_request(text, obs, segments)).encode("utf-8")
        headers = {"Content-Type": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        raw = self.transport(self.url, headers, body, self.timeout)
        try:
            response = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ServiceError(f"VLM endpoint answered non-JSON: {raw[:200]!r}") from err
        return self.parse_response(response, segments)
