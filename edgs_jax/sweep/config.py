"""What a sweep computes: its settings (``SweepConfig``), its objects (``ObjectSource``) and their hash.

Everything that changes a row is part of the configuration and of its hash
(``config_hash``): the settings, the verification protocol's figures, every
object's identity (built-in name, or mesh file geometry hash, scale, mass,
material) and the package version. How the work runs (engine, workers,
cluster address) is not: any engine continues any other's directory.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from edgs_jax.errors import InputError
from edgs_jax.verify.protocol import STOPS, ProtocolSettings

VERIFY_CHOICES = ("pull", "none")
SAMPLES_PER_NOMINAL = 4  # wrist poses per sampled nominal pose: D, a perturbation, and both flipped
DEFAULT_DENSITY = 500.0  # kg/m^3 of a mesh file's solid when neither mass nor density is given


@dataclass(frozen=True)
class SweepConfig:
    """Settings of a sweep (see ``work.py`` for what each does to a grasp).

    grasps: candidates per object. chunk: candidates per work unit (a multiple of
    ``SAMPLES_PER_NOMINAL``; one Parquet part each; the batch shape, so one compile).
    seed: sampling seed. verify: "pull" (DexGraspBench's protocol on the force-closure
    candidates, MuJoCo C) or "none". verify_stop: what a pull's broken check stops
    ("candidate": every pull of its candidate, as DexGraspBench; "direction": that pull only,
    so every direction's figures are complete; the verdicts are the same). refine_steps: Adam
    steps of ``kernels.refine_grasps`` on every candidate before it is closed and scored again
    (0: off); refine_rate: its
    learning rate. sigma: (6,) the Gaussian about each nominal pose (3 m, 3 rad,
    ``kernels.sample_wrist_poses``). tilt: rad, the approach's largest tilt from the
    surface normal. field_nodes: the object field's nodes per axis. num_edges,
    torsion (m), min_active, max_penetration (m), closing_steps, closing_refine,
    approach_travel (m), approach_standoff (m): as ``PlannerConfig``. mu: friction
    (None: the object's material's). protocol: the verification's ``ProtocolSettings``.
    """

    grasps: int = 256
    chunk: int = 64
    seed: int = 0
    verify: str = "pull"
    verify_stop: str = "candidate"
    refine_steps: int = 0
    refine_rate: float = 0.5
    sigma: tuple = (0.005, 0.005, 0.01, 0.1, 0.1, 0.1)
    tilt: float = 0.5
    field_nodes: int = 40
    num_edges: int = 8
    torsion: float = 0.02
    min_active: int = 2
    max_penetration: float = 0.003
    closing_steps: int = 24
    closing_refine: int = 5
    approach_travel: float = 0.03
    approach_standoff: float = 0.005
    mu: float | None = None
    protocol: ProtocolSettings = field(default_factory=ProtocolSettings)

    def __post_init__(self):
        for name in ("grasps", "chunk"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"{name} must be a positive integer, got {v!r}")
        if self.chunk % SAMPLES_PER_NOMINAL:
            raise InputError(f"chunk must be a multiple of {SAMPLES_PER_NOMINAL}, got {self.chunk}")
        if self.verify not in VERIFY_CHOICES:
            raise InputError(f"verify must be one of {VERIFY_CHOICES}, got {self.verify!r}")
        if self.verify_stop not in STOPS:
            raise InputError(f"verify_stop must be one of {STOPS}, got {self.verify_stop!r}")
        if isinstance(self.refine_steps, bool) or not isinstance(self.refine_steps, int) or self.refine_steps < 0:
            raise InputError(f"refine_steps must be an integer >= 0 (0: no refinement), got {self.refine_steps!r}")
        if len(self.sigma) != 6 or not all(s >= 0 for s in self.sigma):
            raise InputError(f"sigma must be 6 standard deviations >= 0 (3 m, 3 rad), got {self.sigma!r}")
        if self.mu is not None and not 0.0 < self.mu < 5.0:
            raise InputError(f"mu must lie in (0, 5) or be None (the material's), got {self.mu}")
        object.__setattr__(self, "sigma", tuple(float(s) for s in self.sigma))

    def to_json(self) -> dict:
        """The settings as a JSON object (the protocol's figures included)."""
        out = dataclasses.asdict(self)
        out["sigma"] = list(self.sigma)
        out["protocol"] = {k: (list(map(list, v)) if k == "directions" else v)
                           for k, v in dataclasses.asdict(self.protocol).items()}
        return out

    @classmethod
    def from_json(cls, data: dict) -> SweepConfig:
        """Inverse of ``to_json``."""
        data = dict(data)
        protocol = dict(data.pop("protocol"))
        protocol["directions"] = tuple(tuple(d) for d in protocol["directions"])
        return cls(**{**data, "sigma": tuple(data["sigma"])}, protocol=ProtocolSettings(**protocol))

    @property
    def chunks(self) -> int:
        """Work units per object."""
        return -(-self.grasps // self.chunk)


@dataclass(frozen=True)
class ObjectSource:
    """One object of a sweep: a built-in name, or a mesh file and how to read it.

    name: the object's name in the output (unique in a sweep). path: the mesh file
    (None for a built-in object). mesh_hash: the file's geometry hash (filled by
    ``resolve_objects``). scale, mass, density, material: ``objects.from_mesh``'s.
    """

    name: str
    path: str | None = None
    mesh_hash: str = ""
    scale: float = 1.0
    mass: float | None = None
    density: float | None = None
    material: str = "plastic"

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def identity(self) -> dict:
        """What makes the object what it is (no file path: a moved file is the same object)."""
        out = self.to_json()
        out.pop("path")
        out["kind"] = "builtin" if self.path is None else "mesh"
        return out


def _mesh_files(folder: Path) -> list[Path]:
    from edgs_jax.objects.mesh_file import FORMATS

    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in FORMATS)


def resolve_objects(inputs, scale: float = 1.0, mass: float | None = None, density: float | None = None,
                    material: str = "plastic") -> list[ObjectSource]:
    """``ObjectSource`` per input: a built-in name, a mesh file, or a folder (its mesh files, by name).

    Mesh files get ``scale``, ``material`` and ``mass`` or ``density`` (default ``DEFAULT_DENSITY``);
    their geometry is read, checked and hashed here (no convex decomposition).
    """
    from edgs_jax import objects
    from edgs_jax.objects.mesh_file import FORMATS, default_name, mesh_hash

    if isinstance(inputs, (str, Path)):
        inputs = [inputs]
    inputs = list(inputs)
    if not inputs:
        raise InputError("give at least one object: a built-in name, a mesh file or a folder of them")
    if mass is not None and density is not None:
        raise InputError(f"give mass or density for the mesh files, not both (got {mass}, {density})")
    if mass is None and density is None:
        density = DEFAULT_DENSITY
    known = objects.names()
    sources: list[ObjectSource] = []
    for item in inputs:
        text = str(item)
        p = Path(text)
        if text in known and not p.exists():
            sources.append(ObjectSource(name=text))
            continue
        if p.is_dir():
            files = _mesh_files(p)
            if not files:
                raise InputError(f"folder {text!r} holds no mesh files ({', '.join(FORMATS)})")
        elif p.suffix.lower() in FORMATS:
            files = [p]
        else:
            raise InputError(f"object {text!r} is neither a built-in object ({', '.join(known)}) nor a mesh file "
                             f"({', '.join(FORMATS)}) nor a folder of them")
        for f in files:
            sources.append(ObjectSource(name=default_name(f), path=str(f.resolve()), mesh_hash=mesh_hash(f, scale),
                                        scale=float(scale), mass=mass, density=density, material=material))
    seen: dict[str, ObjectSource] = {}
    for s in sources:
        if s.name in seen:
            raise InputError(f"two objects of the sweep are named {s.name!r} ({seen[s.name].path or 'built-in'} and "
                             f"{s.path or 'built-in'}); rename a file")
        seen[s.name] = s
    return sources


def sweep_identity(config: SweepConfig, sources: list[ObjectSource], version: str) -> dict:
    """The JSON object whose hash is the configuration hash."""
    return {"package_version": version, "settings": config.to_json(), "objects": [s.identity for s in sources]}


def config_hash(identity: dict) -> str:
    """Hex SHA-256 (first 16 digits) of the identity's canonical JSON."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def describe_difference(old: dict, new: dict, prefix: str = "") -> list[str]:
    """Human-readable differences between two identities ("settings.grasps: 16 there, 32 here")."""
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key, "<absent>"), new.get(key, "<absent>")
        name = f"{prefix}{key}"
        if isinstance(a, dict) and isinstance(b, dict):
            out += describe_difference(a, b, name + ".")
        elif a != b:
            if key == "objects" and isinstance(a, list) and isinstance(b, list):
                names_a, names_b = [o.get("name") for o in a], [o.get("name") for o in b]
                if names_a != names_b:
                    out.append(f"objects: {names_a} there, {names_b} here")
                    continue
                for oa, ob in zip(a, b):
                    out += describe_difference(oa, ob, f"objects[{oa.get('name')}].")
                continue
            out.append(f"{name}: {a!r} there, {b!r} here")
    return out
