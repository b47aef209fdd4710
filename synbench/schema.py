"""The typed, ranged schema of every config key, checked after composition (docs/decisions.md D33).

What: one pydantic v2 model per config group (conf/<group>/*.yaml), the top-level keys of
conf/config.yaml and the experiment presets' keys (experiment_name, seeds, networks, reproduce.*).
Every leaf is a :class:`Leaf`: its type (int, finite float, bool, str, a name from a set, a list,
a [lo, hi] pair, a free dict), its range or names, and whether ``null`` is allowed. After the leaves,
:data:`RULES` check what spans keys (the spawn inside the lane, an NCP preset's sizes, seeds driven
in VISTA among the trained ones, ...).

Why: OmegaConf and Hydra check that a key exists, not its value, so ``simulate.episodes=0`` or
``train.lr=nan`` used to run into a traceback deep in a stage, or ran and wrote meaningless
results. :func:`check` (called by synbench.config.validate, so by every command that composes,
before any work) refuses the first bad key in one line: ``config key simulate.episodes=0: must be
an int >= 1`` (a :class:`synbench.errors.UserError`: exit code 2).

How to add a key: give it a default and a one-line comment in its YAML (the comment stays the one
description of the key; the schema does not repeat it), then a field in the group's model below
with its Leaf (``int_(ge=1)``, ``float_(gt=0)``, ``name(...)``, ``list_(...)``, ``pair(...)``; ``null=True``
only where the YAML allows null). A key only some options of a group have (model.fast) gets the
default ``= None`` (absent is fine; an explicit null still goes through its Leaf). A rule across keys
is a function ``rule(c) -> None`` over the plain container c, added to RULES, that calls
:func:`refuse`. tests/test_schema.py fails until YAML and schema agree, and draws bad values for
every leaf from the Leaf itself.

The name sets are the ones the code checks. Those in light modules are imported; those whose module
imports torch, pandas or numba (registries of cells, solvers, wirings, worlds ...) are copied here, so
that composing a config stays fast, and tests/test_schema.py asserts that each copy equals the code's.
"""
from __future__ import annotations

import math
import re
import sys
import warnings
from dataclasses import dataclass, field
from typing import Annotated, Any, Callable, Optional

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError
from pydantic_core import PydanticCustomError

from synbench.data.vista_trace import CODECS
from synbench.errors import UserError
from synbench.executors import EXECUTORS, SLURM_CLUSTERS
from synbench.sim.reference import REFERENCES
from synbench.stages.bench import BENCHES

# ------------------------------------------------------------------- name sets (copies: see the docstring)
CELLS = ("cfc", "ctrnn", "eec", "lrc", "lstm", "ltc", "mixed", "sctrnn", "sltc")   # synbench.neurons.CELLS
DISCRETE_CELLS = ("cfc", "lrc", "lstm")     # cells whose update() replaces the solver (cell.discrete)
ELASTANCES = ("interp", "asymmetric", "symmetric")   # synbench.neurons.lrc.ELASTANCES
LRC_UPDATES = ("explicit", "hybrid")                 # synbench.neurons.lrc.UPDATES
SATURATED_CELLS = ("sctrnn", "sltc")        # cells the saturated_euler solver takes (hasattr(cell, "saturated"))
SOLVERS = ("euler", "fused", "rk4", "saturated_euler")                    # synbench.neurons.SOLVERS
CONSTRAINTS = ("softplus", "clamp")                                       # synbench.neurons.cells.CONSTRAINTS
WIRINGS = ("fully", "ncp", "random")                                      # synbench.neurons.wirings.WIRINGS
WORLDS = ("external", "replay", "roadsim", "vista")                       # synbench.sim.worlds.WORLDS
SOURCES = ("ncp_h5", "sim", "udacity", "video", "vista")                  # synbench.data.sources.SOURCES
ROADSIM_SEASONS = ("summer", "winter")                                    # synbench.roadsim.SEASONS
DATA_SEASONS = ("summer", "winter", "other")                              # synbench.data.validate.SEASONS
SPLITS = ("train", "val", "test")                                         # synbench.roadsim.road.SPLITS
INTERPOLATIONS = ("area", "linear", "cubic", "nearest")                   # synbench.data.readers_common
CAMERAS = ("center", "left", "right")                                     # synbench.data.sources.udacity
VIDEO_LABELS = ("auto", "curvature", "steering", "yaw_rate")              # synbench.data.sources.video._label
GPL_VIEWS = ("auto", "render", "synthesize")                              # synbench.stages.augment.VIEWS
OUTPUT_SCALINGS = ("range", "std", "none")                                # synbench.training.OUTPUT_SCALINGS
WEIGHT_BY = ("target", "prediction")                                      # synbench.metrics.openloop.WEIGHT_BY
CONSTANT_POLICIES = ("zero", "skip")                                      # synbench.metrics.activity
VARIANTS = ("ncp2020", "original")                                        # synbench.perception.visualbackprop
FRAME_SOURCES = ("dataset", "roadsim")                                    # synbench.stages.saliency.FRAME_SOURCES
CRASH_MODES = ("seeds", "barnard", "fisher")                              # synbench.report.claims.CRASH_MODES
INTERVALS = ("welch", "bootstrap")                                        # synbench.metrics.seed_tests.INTERVALS
ADJUSTMENTS = ("holm", "bh", "none")                                      # synbench.metrics.stats.ADJUSTMENTS
STAGE_ORDER = ("ingest", "augment", "render", "wiring", "train", "export", "evaluate", "simulate", "stress", "trace",
               "vista", "references", "saliency", "ssim", "report")       # synbench.jobs.STAGE_ORDER
STRESS_FAMILIES = ("noise", "fog", "defocus_blur", "motion_blur", "contrast", "darken", "overexpose", "dirt",
                   "jpeg")                          # noise, fog + synbench.perception.corruptions.FAMILIES
UNSEEN_LOOKS = ("fog", "dusk", "autumn")                                          # synbench.roadsim.looks.UNSEEN_LOOKS
AUTO_TRUE_FALSE = ("auto", "true", "false")   # perf.compile, reproduce.vista.run, bench.simulate_vista, report.screenshot
SEASON_CHOICES = ("summer", "winter", "all")
DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("auto", "fp32", "bf16")                                     # synbench.perception.precision
MEMORY_FORMATS = ("auto", "channels_last", "contiguous")                  # synbench.perception.precision
RENDER_BACKENDS = ("auto", "numba", "numpy")                              # synbench.roadsim.render
REPLAY_SPLITS = ("held_out", "train", "val", "test", "guard")             # synbench.sim.replay._only_split
POSE_FROM = ("auto", "recorded", "integrate")                             # synbench.sim.replay
STEERS = ("expert", "policy")                                             # synbench.bench.simulate
SALIENCY_SPLITS = ("test", "val", "train")
NOISE_PARAMETERS = ("std", "variance")                                    # synbench.perception.noise.noise_std
EVAL_SPLITS = ("auto", "test", "val")
STEERING_UNITS = ("rad", "deg")
SEED_MAX = 2**32 - 1                  # numpy's seed range (np.random.seed takes 0 .. 2**32 - 1)


# ----------------------------------------------------------------------------------------- leaves
def _num(x: float) -> str:
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        return str(int(x)) if abs(x) >= 1e4 or x == 0 else repr(x)
    return repr(x)


@dataclass(frozen=True)
class Leaf:
    """One key's type and range. kind: int | float (finite) | bool | str | name | list | pair | dict.

    ge/gt/le/lt: bounds of an int or float. names: the allowed words of a ``name``, or words allowed
    beside a number or list (reproduce.jobs: auto | int). bools: a YAML true/false is allowed too
    (``auto | true | false`` keys); lower: names compared lower-cased, as the consumer does. null:
    None allowed. item: the Leaf of each element of a list or pair; min_len/max_len: list length;
    distinct: elements distinct; lo_lt_hi: a pair needs lo < hi (else lo <= hi). pattern: a regular
    expression a str, or a name outside ``names``, must match. note: said after the allowed values in
    the error; text: the allowed values in words instead of the generated ones. registry:
    "module:NAME" of the code registry that ``names`` copies: once that module is imported (so a
    plugin may have registered more), its names are the allowed ones. label: what a name is
    ("model"): a list's unknown item is then said as the registries say it, ``unknown model 'gru';
    valid: ...``. extra: a further check of an allowed-looking value, returning why not (or None).
    """
    kind: str
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    names: tuple = ()
    bools: bool = False
    lower: bool = False
    null: bool = False
    item: "Leaf | None" = None
    min_len: int = 0
    max_len: int | None = None
    distinct: bool = False
    lo_lt_hi: bool = False
    pattern: str | None = None
    note: str = ""
    label: str = ""
    text: str = ""
    registry: str = ""
    extra: Callable[[Any], str | None] | None = field(default=None, compare=False)

    # ------------------------------------------------------------------ names
    def allowed(self) -> tuple:
        """The allowed names: the live registry's once its module is imported, else the copy."""
        if self.registry:
            mod, attr = self.registry.split(":")
            m = sys.modules.get(mod)
            reg = getattr(m, attr, None) if m is not None else None
            if reg is not None:
                return tuple(reg.names()) if hasattr(reg, "names") else tuple(sorted(reg))
        return self.names

    # ------------------------------------------------------------------ description
    def _range(self) -> str:
        lo = (">=", self.ge) if self.ge is not None else (">", self.gt) if self.gt is not None else None
        hi = ("<=", self.le) if self.le is not None else ("<", self.lt) if self.lt is not None else None
        if lo and hi:
            if lo[1] == hi[1]:
                return f" = {_num(lo[1])}"
            return f" in {'[' if lo[0] == '>=' else '('}{_num(lo[1])}, {_num(hi[1])}{']' if hi[0] == '<=' else ')'}"
        if lo or hi:
            op, v = lo or hi
            return f" {op} {_num(v)}"
        return ""

    def what(self, plural: bool = False) -> str:
        """Noun phrase of the allowed values: 'an int >= 1', 'finite numbers in [0, 1]'."""
        s = "s" if plural else ""
        a = "" if plural else "a "
        if self.kind == "int":
            base = f"{'' if plural else 'an '}int{s}{self._range()}"
        elif self.kind == "float":
            base = f"{a}finite number{s}{self._range()}"
        elif self.kind == "bool":
            base = "true or false"
        elif self.kind == "str":
            base = f"{'' if plural else 'a '}{'non-empty ' if self.min_len else ''}string{s}"
        elif self.kind == "name":
            if plural:
                base = f"names among {', '.join(self.allowed())}"
            else:
                alts = list(self.allowed()) + ([self.note_pattern()] if self.pattern else [])
                base = f"not valid; valid: {', '.join(alts)}"
        elif self.kind == "list":
            items = f"{'distinct ' if self.distinct else ''}{self.item.what(plural=True) if self.item else 'values'}"
            if self.max_len is not None and self.min_len == self.max_len:
                base = f"{a}list{s} of {self.max_len} {items}"
            else:
                size = "non-empty " if self.min_len == 1 else f"at least {self.min_len}-long " if self.min_len else ""
                most = f"at most {self.max_len} " if self.max_len is not None else ""
                base = f"{a}{size}list{s} of {most}{items}"
        elif self.kind == "pair":
            base = f"[lo, hi] with lo {'<' if self.lo_lt_hi else '<='} hi, both {self.item.what(plural=True)}"
        elif self.kind == "dict":
            base = f"{a}mapping{s}"
        else:  # pragma: no cover
            base = self.kind
        if self.names and self.kind not in ("name",):
            base = f"{' or '.join(self.names)} or {base}"
        if self.bools and self.kind == "name":
            base += " (a YAML true/false counts)"
        if self.null:
            base += " or null"
        return base

    def note_pattern(self) -> str:
        return {r"cuda:\d+": "cuda:N"}.get(self.pattern, f"a match of {self.pattern}")

    def describe(self) -> str:
        if self.text:
            return f"must be {self.text}"
        what = self.what()
        head = what if what.startswith("not valid") else f"must be {what}"
        return head + (f" ({self.note})" if self.note else "")

    # ------------------------------------------------------------------ check
    def ok(self, v: Any) -> bool:
        """True when v is allowed."""
        if v is None:
            return self.null
        if self.bools and isinstance(v, bool):
            return True
        if self.names and isinstance(v, str) and (v.lower() if self.lower else v) in self.allowed():
            return True
        k = self.kind
        if k == "int":
            good = isinstance(v, int) and not isinstance(v, bool) and self._in_range(v)
        elif k == "float":
            good = (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    and self._in_range(v))
        elif k == "bool":
            good = isinstance(v, bool)
        elif k == "str":
            good = isinstance(v, str) and len(v) >= self.min_len and (
                self.pattern is None or re.fullmatch(self.pattern, v) is not None)
        elif k == "name":
            good = isinstance(v, str) and self.pattern is not None and re.fullmatch(self.pattern, v) is not None
        elif k == "list":
            good = (isinstance(v, list) and len(v) >= self.min_len
                    and (self.max_len is None or len(v) <= self.max_len)
                    and (self.item is None or all(self.item.ok(x) for x in v))
                    and (not self.distinct or len({repr(x) for x in v}) == len(v)))
        elif k == "pair":
            good = (isinstance(v, list) and len(v) == 2 and all(self.item.ok(x) for x in v)
                    and (v[0] < v[1] if self.lo_lt_hi else v[0] <= v[1]))
        elif k == "dict":
            good = isinstance(v, dict)
        else:  # pragma: no cover
            raise ValueError(f"unknown leaf kind {k!r}")
        return bool(good) and (self.extra is None or self.extra(v) is None)

    def _in_range(self, v) -> bool:
        return ((self.ge is None or v >= self.ge) and (self.gt is None or v > self.gt)
                and (self.le is None or v <= self.le) and (self.lt is None or v < self.lt))

    def validate(self, v: Any) -> Any:
        if not self.ok(v):
            msg = self.describe()
            it = self.item
            if self.kind == "list" and isinstance(v, list) and it is not None and it.kind == "name" and it.label:
                bad = [x for x in v if not it.ok(x)]
                if bad:
                    msg = f"unknown {it.label} {bad[0]!r}; valid: {', '.join(it.allowed())}"
            if self.extra is not None and v is not None:
                why = self.extra(v) if self._shape_ok(v) else None
                if why:
                    msg = why
            raise PydanticCustomError("synbench_leaf", "{allowed}", {"allowed": msg})
        return v

    def _shape_ok(self, v) -> bool:
        try:
            return Leaf(**{**self.__dict__, "extra": None}).ok(v)
        except Exception:  # noqa: BLE001
            return False


def _leaf(kind: str, **kw) -> Any:
    spec = Leaf(kind, **kw)
    return Annotated[Any, spec, AfterValidator(spec.validate)]


def int_(**kw) -> Any:
    return _leaf("int", **kw)


def float_(**kw) -> Any:
    return _leaf("float", **kw)


def bool_(**kw) -> Any:
    return _leaf("bool", **kw)


def str_(nonempty: bool = True, **kw) -> Any:
    return _leaf("str", min_len=1 if nonempty else 0, **kw)


def name(names, **kw) -> Any:
    return _leaf("name", names=tuple(names), **kw)


def list_(item: Leaf | None, **kw) -> Any:
    return _leaf("list", item=item, **kw)


def pair(item: Leaf, **kw) -> Any:
    return _leaf("pair", item=item, **kw)


def dict_(**kw) -> Any:
    return _leaf("dict", **kw)


def leaf_of(annotation) -> Leaf | None:
    """The Leaf in a field's Annotated metadata (None for a nested model)."""
    for m in getattr(annotation, "__metadata__", ()):
        if isinstance(m, Leaf):
            return m
    return None


# items of lists and pairs
I_SEED = Leaf("int", ge=0, le=SEED_MAX)
I_POS = Leaf("int", ge=1)
I_NONNEG = Leaf("int", ge=0)
F_NONNEG = Leaf("float", ge=0)
F_POS = Leaf("float", gt=0)
F_UNIT = Leaf("float", ge=0, le=1)
S_ANY = Leaf("str", min_len=1)
HW = Leaf("list", item=I_POS, min_len=2, max_len=2)        # [H, W] px

SEED = int_(ge=0, le=SEED_MAX)
POS_INT = int_(ge=1)
NONNEG_INT = int_(ge=0)
POS = float_(gt=0)
NONNEG = float_(ge=0)
FINITE = float_()
BOOL = bool_()
TEXT = str_()
HEADING = float_(gt=0, le=math.pi)
NOISE_LEVELS = list_(F_NONNEG, min_len=1, distinct=True)


class Group(BaseModel):
    """A config group: every key declared, no other key."""
    model_config = ConfigDict(extra="forbid")


# --------------------------------------------------------------------------------------- groups
class Model(Group):
    name: name(CELLS, registry="synbench.neurons.cells:CELLS")
    solver: name(SOLVERS, null=True, registry="synbench.neurons.solvers:SOLVERS",
                 note="null only for the discrete cells cfc, lstm, lrc")
    ode_unfolds: int_(ge=1) = None
    elapsed_time: POS = None
    state_clip: NONNEG = None
    epsilon: NONNEG = None
    constraint: name(CONSTRAINTS) = None
    fast: BOOL = None
    gap_init: pair(F_NONNEG) = None
    elastance: name(ELASTANCES) = None      # lrc only
    forget_gate: BOOL = None                # lrc only
    update: name(LRC_UPDATES) = None        # lrc only
    lr: POS = None                          # a cell's own peak learning rate, in place of train.lr (lrc)


class NcpPreset(Group):
    inter: POS_INT
    command: POS_INT
    motor: int_(ge=1, le=1, note="the policy steers with one output")
    sensory_fanout: POS_INT
    inter_fanout: POS_INT
    recurrent_command: NONNEG_INT
    motor_fanin: POS_INT


class Wiring(Group):
    name: name(WIRINGS, registry="synbench.neurons.wirings:WIRINGS")
    motor: int_(ge=1, le=1, note="the policy steers with one output") = None
    self_connections: BOOL = None
    density: float_(gt=0, le=1) = None
    presets: dict[Annotated[int, Field(ge=1)], NcpPreset] = None


class Platform(Group):
    name: TEXT
    lane_width_m: POS
    camera_height_m: POS
    camera_pitch_rad: float_(gt=-math.pi / 2, lt=math.pi / 2)
    wheelbase_m: POS
    speed_mps: POS
    gpl_lateral_max_m: NONNEG
    gpl_yaw_max_rad: float_(ge=0, lt=math.pi / 2)
    gpl_omega: POS


class DataVehicle(Group):
    wheelbase_m: POS
    steering_ratio: POS


class DataCamera(Group):
    fx: float_(gt=0, null=True)
    fy: float_(gt=0, null=True)
    cx: float_(null=True)
    cy: float_(null=True)
    hfov_deg: float_(gt=0, lt=180)
    height_m: POS
    pitch_rad: float_(gt=-math.pi / 2, lt=math.pi / 2)


def _sign(v) -> str | None:
    return None if v in (-1, 1) else "must be 1 or -1 (a sign)"


class DataUdacity(Group):
    camera: name(CAMERAS)
    log_steering_to_wheel_rad: POS
    log_steering_sign: float_(ge=-1, le=1, extra=_sign, text="1 or -1 (a sign)")
    log_fps: POS
    speed_to_mps: POS
    angle_sign: float_(ge=-1, le=1, extra=_sign, text="1 or -1 (a sign)")


class DataVideo(Group):
    csv: str_(null=True)
    label: name(VIDEO_LABELS)
    steering_unit: name(STEERING_UNITS)


class DataVista(Group):
    min_speed_mps: NONNEG
    max_curvature: POS


class TraceMargin(Group):
    lateral_m: NONNEG
    yaw_rad: float_(ge=0, lt=math.pi / 2)
    forward_m: float_(gt=0, null=True)


class DataTrace(Group):
    out: str_(null=True)
    episodes: list_(I_NONNEG, min_len=1, distinct=True, null=True)
    split: name(SPLITS, null=True)
    codec: name(CODECS)
    margin: Optional[TraceMargin]


class DataNcpH5(Group):
    images_key: TEXT
    time_key: TEXT
    label_key: TEXT
    speed_key: str_(null=True)
    speed_mps: POS


def _crop_order(v) -> str | None:
    return None if v[0] < v[2] and v[1] < v[3] else "must be [x0, y0, x1, y1] px with x0 < x1 and y0 < y1"


class Data(Group):
    name: str_(null=True)
    season: name(DATA_SEASONS)
    crop: list_(I_NONNEG, min_len=4, max_len=4, null=True, note="[x0, y0, x1, y1] px, x0 < x1, y0 < y1",
                extra=_crop_order)
    size: list_(I_POS, min_len=2, max_len=2, null=True, note="[H, W] px")
    interpolation: name(INTERPOLATIONS)
    val_fraction: float_(ge=0, lt=1)
    block_s: float_(ge=0, null=True, note="0 is refused by the reader: synbench.data.readers_common")
    guard_s: NONNEG
    max_gap_s: POS
    max_frames: int_(ge=1, null=True)
    max_read_gb: POS
    max_frame_mpix: POS
    allow_gray: BOOL
    vehicle: DataVehicle
    camera: DataCamera
    udacity: DataUdacity
    video: DataVideo
    vista: DataVista
    trace: DataTrace
    ncp_h5: DataNcpH5


class Road(Group):
    length_m: POS
    ds_m: POS
    lead_in_m: NONNEG
    kappa_max: POS
    kappa_min: POS
    p_straight: float_(ge=0, le=1)
    arc_m: pair(F_POS)
    ramp_m: pair(F_POS)
    max_heading_deg: float_(gt=0, lt=90)
    lane_width_m: POS
    shoulder_m: NONNEG
    lane_center_m: FINITE
    end_margin_m: NONNEG


class RoadCamera(Group):
    height: POS_INT
    width: POS_INT
    hfov_deg: float_(gt=0, lt=180)
    pitch_deg: float_(gt=-90, lt=90)
    height_m: POS
    max_dist_m: POS


class Look(Group):
    texture_seed: SEED


class Car(Group):
    speed: POS
    speed_spread: NONNEG
    wheelbase_m: POS
    steering_ratio: POS
    max_steer_rad: float_(gt=0, lt=math.pi / 2)
    steer_tau_s: NONNEG


class Crash(Group):
    road_width_m: POS
    max_heading_rad: HEADING


class Spawn(Group):
    s_m: NONNEG
    lateral_m: FINITE
    yaw_rad: float_(gt=-math.pi / 2, lt=math.pi / 2)


class Expert(Group):
    omega: POS
    zeta: POS
    preview_s: NONNEG
    noise_kappa: NONNEG
    wander_m: NONNEG
    noise_tau_s: NONNEG


class Dataset(Group):
    train_episodes: POS_INT
    val_episodes: NONNEG_INT
    frames: POS_INT
    lateral_jitter_m: NONNEG
    yaw_jitter_rad: float_(ge=0, lt=math.pi / 2)


class Preview(Group):
    columns: POS_INT
    steps: POS_INT


class RoadBench(Group):
    resolutions: list_(HW, min_len=1)
    batch: POS_INT
    steps: POS_INT


class Roadsim(Group):
    dt: POS
    backend: name(RENDER_BACKENDS)
    road: Road
    camera: RoadCamera
    look: Look
    car: Car
    crash: Crash
    spawn: Spawn
    expert: Expert
    dataset: Dataset
    preview: Preview
    bench: RoadBench


class Photometric(Group):
    enabled: BOOL
    brightness: NONNEG
    contrast: pair(F_NONNEG)
    saturation: pair(F_NONNEG)


class AugmentPhotometric(Photometric):
    copies: NONNEG_INT


class Gpl(Group):
    enabled: BOOL
    ratio: POS
    snippet_len: POS_INT
    lateral_max_m: NONNEG
    yaw_max_rad: float_(ge=0, lt=math.pi / 2)
    omega: POS
    zeta: POS
    views: name(GPL_VIEWS)


class Augment(Group):
    seq_len: POS_INT
    keep_original: BOOL
    photometric: AugmentPhotometric
    gpl: Gpl
    figure: BOOL
    figure_snippets: NONNEG_INT


class Head(Group):
    k: POS_INT
    layers: list_(Leaf("list", item=I_POS, min_len=3, max_len=3), min_len=1,
                  note="[filters, kernel, stride] per conv layer, each >= 1")


class Train(Group):
    epochs: POS_INT
    max_steps_per_epoch: int_(ge=1, null=True)
    seq_len: POS_INT
    batch_size: POS_INT
    lr: POS
    warmup_steps: NONNEG_INT
    weight_decay: NONNEG
    grad_clip: POS
    output_scaling: name(OUTPUT_SCALINGS)
    output_fill: float_(gt=0, le=1)
    label_quantiles: pair(F_UNIT, lo_lt_hi=True)
    checkpoint_every: NONNEG_INT
    photometric: Photometric
    label_scale: POS
    wmse_alpha: NONNEG
    wmse_weight_by: name(WEIGHT_BY)
    use_augmented: BOOL
    val_batch: POS_INT
    eval_split: name(EVAL_SPLITS)
    progress: BOOL
    head: Head


class Simulate(Group):
    episodes: POS_INT
    seasons: list_(Leaf("name", names=DATA_SEASONS), min_len=1, distinct=True)
    noise_levels: NOISE_LEVELS
    noise_parameter: name(NOISE_PARAMETERS)
    seconds: POS
    steps: int_(ge=1, null=True)
    spawn_s_m: float_(ge=0, null=True)
    spawn_lateral_m: NONNEG
    spawn_yaw_rad: float_(ge=0, lt=math.pi / 2)
    constant_neuron: name(CONSTANT_POLICIES)
    lipschitz_warmup_steps: NONNEG_INT
    references: list_(Leaf("name", names=tuple(REFERENCES), label="reference driver"), distinct=True)
    write_steps: BOOL
    figures: BOOL
    figure_season: name(DATA_SEASONS)
    figure_episode: NONNEG_INT
    figure_neuron: int_(ge=0, null=True)


def _increasing(v) -> str | None:
    return None if all(a < b for a, b in zip(v, v[1:])) else "give increasing severities"


class Stress(Group):
    families: list_(Leaf("name", names=STRESS_FAMILIES, label="stress family"), min_len=1, distinct=True)
    noise_ladder: list_(F_POS, min_len=1, extra=_increasing)
    fog_visibility_m: list_(F_POS, distinct=True)
    ladders: dict_(null=True)
    looks: list_(Leaf("name", names=UNSEEN_LOOKS, label="look"), distinct=True)
    seasons: list_(Leaf("name", names=ROADSIM_SEASONS), min_len=1, distinct=True)
    episodes: POS_INT
    seconds: POS
    batched: BOOL
    target: float_(gt=0, lt=1)


class Sim(Group):
    name: name(WORLDS, registry="synbench.sim.worlds:WORLDS")
    # external
    python: str_(null=True) = None
    worker: str_(null=True) = None
    config: dict_() = None
    timeout_s: POS = None
    shared_memory: BOOL = None
    # replay, vista, external
    road_width: POS = None
    max_heading_rad: HEADING = None
    # replay
    path: str_(null=True) = None
    segment_seconds: POS = None
    search_frames: POS_INT = None
    split: name(REPLAY_SPLITS, null=True) = None
    pose_from: name(POSE_FROM) = None
    # vista
    traces: list_(S_ANY) = None
    wheel_base: POS = None
    steering_ratio: POS = None
    car_length: POS = None
    car_width: POS = None
    camera: TEXT = None
    render_scale: POS_INT = None
    camera_size: list_(I_POS, min_len=2, max_len=2, null=True, note="[H, W] px") = None
    render_view_only: BOOL = None
    msaa: BOOL = None
    fast_logging: BOOL = None
    speed: float_(gt=0, null=True) = None
    bgr: BOOL = None
    dt: POS = None
    season: name(DATA_SEASONS) = None
    reference_preview_s: float_(ge=0, null=True) = None


class Saliency(Group):
    variant: name(VARIANTS, registry="synbench.perception.visualbackprop:VARIANTS")
    abs: BOOL
    frames: POS_INT
    seasons: list_(Leaf("name", names=DATA_SEASONS), min_len=1, distinct=True)
    noise_levels: NOISE_LEVELS
    noise_parameter: name(NOISE_PARAMETERS)
    source: name(FRAME_SOURCES, registry="synbench.stages.saliency:FRAME_SOURCES")
    sample_seed: SEED
    warmup_steps: NONNEG_INT
    dataset: str_(null=True)
    split: name(SALIENCY_SPLITS)
    batch_size: POS_INT
    plot_frames: NONNEG_INT


class Report(Group):
    alpha: float_(gt=0, lt=1)
    crash_test: name(CRASH_MODES)
    interval: name(INTERVALS)
    multiplicity: name(ADJUSTMENTS)
    converge_tol: NONNEG
    outlier_factor: float_(ge=1)
    n_boot: int_(ge=100)
    boot_seed: SEED
    noisy_level: NONNEG
    html: BOOL
    screenshot: name(AUTO_TRUE_FALSE, bools=True, lower=True)
    figures: BOOL
    notes: list_(Leaf("str"))
    compare: str_(null=True)


class Bench(Group):
    what: name(BENCHES)
    repeats: POS_INT
    head_batch: POS_INT
    head_height: POS_INT
    head_width: POS_INT
    head_repeats: int_(ge=1, null=True)
    head_bf16: BOOL
    head_policy_batch: NONNEG_INT
    steer: name(STEERS)
    simulate_vista: name(AUTO_TRUE_FALSE, bools=True, lower=True)
    vista_episodes: POS_INT
    vista_steps: POS_INT
    simulate_external: BOOL
    train_sizes: list_(HW)
    train_cells: list_(Leaf("name", names=CELLS, label="model", registry="synbench.neurons.cells:CELLS"),
                       distinct=True, names=("all",))
    train_parts: BOOL = None


class Perf(Group):
    compile: name(AUTO_TRUE_FALSE, bools=True, lower=True, note="env SYNBENCH_COMPILE sets the default")
    auto_min_frames: NONNEG_INT
    cache_dir: str_(null=True)
    keep_heap: BOOL


class Paths(Group):
    data: TEXT
    runs: TEXT
    results: TEXT


with warnings.catch_warnings():   # a key named json shadows BaseModel.json (deprecated); the key is the YAML's
    warnings.simplefilter("ignore")

    class Cli(Group):
        json: BOOL
        table: BOOL


NETWORK = {"model": Leaf("name", names=CELLS, label="model", registry="synbench.neurons.cells:CELLS"),
           "wiring": Leaf("name", names=WIRINGS, label="wiring", registry="synbench.neurons.wirings:WIRINGS"),
           "size": Leaf("int", ge=1)}


def _networks(v) -> str | None:
    for i, n in enumerate(v):
        if set(n) != set(NETWORK):
            return f"networks[{i}] has keys {', '.join(map(str, n))}: give {', '.join(NETWORK)}"
        for k, spec in NETWORK.items():
            if not spec.ok(n[k]):
                if spec.label:
                    return f"networks[{i}]: unknown {spec.label} {n[k]!r}; valid: {', '.join(spec.allowed())}"
                return f"networks[{i}].{k}={format_value(n[k])}: {spec.describe()}"
    return None


class ReproduceVista(Group):
    run: name(AUTO_TRUE_FALSE, bools=True, lower=True)
    seeds: list_(I_SEED, distinct=True)
    seasons: list_(Leaf("name", names=ROADSIM_SEASONS), max_len=1,
                   note="one VISTA run per network and seed holds one season: give one of summer, winter, or [] for none")
    episodes: POS_INT
    seconds: POS
    noise_levels: NOISE_LEVELS


class ReproduceRay(Group):
    address: str_(null=True) = None
    cpus: POS_INT
    memory_gb: NONNEG


class ReproduceSlurm(Group):
    cluster: name(SLURM_CLUSTERS)
    partition: str_(null=True) = None
    timeout_min: POS_INT
    cpus: POS_INT
    mem_gb: POS
    poll_s: POS


class Reproduce(Group):
    stages: list_(Leaf("name", names=STAGE_ORDER, label="stage"), min_len=1, distinct=True)
    dry_run: BOOL
    progress: BOOL
    jobs: int_(ge=1, names=("auto",))
    executor: name(EXECUTORS)
    retries: NONNEG_INT
    ray: ReproduceRay
    slurm: ReproduceSlurm
    export: BOOL
    holdout: name(ROADSIM_SEASONS, null=True) = None
    vista: ReproduceVista


def _experiments() -> tuple[str, ...]:
    from synbench.confdir import group_options
    return tuple(group_options("experiment"))


class Config(Group):
    """The whole composed config (without hydra:)."""
    source: name(SOURCES, registry="synbench.data.sources:SOURCES")
    path: str_(null=True)
    size: POS_INT
    season: name(SEASON_CHOICES)
    seed: SEED
    device: name(DEVICES, pattern=r"cuda:\d+")
    threads: int_(ge=0, note="0 = library default; env SYNBENCH_THREADS sets the default")
    precision: name(PRECISIONS, note="env SYNBENCH_PRECISION sets the default")
    memory_format: name(MEMORY_FORMATS)
    root: TEXT
    overwrite: BOOL
    resume: BOOL
    checkpoint: str_(null=True)
    run_name: str_(pattern=r"[^/\\]+", note="a folder name")
    paths: Paths
    cli: Cli
    model: Model
    wiring: Wiring
    platform: Platform
    data: Data
    roadsim: Roadsim
    augment: Augment
    train: Train
    simulate: Simulate
    stress: Stress
    sim: Sim
    saliency: Saliency
    report: Report
    bench: Bench
    perf: Perf
    # experiment presets (conf/experiment/*.yaml, # @package _global_)
    experiment_name: TEXT = None
    seeds: list_(I_SEED, min_len=1, distinct=True) = None
    networks: list_(Leaf("dict"), min_len=1, extra=_networks,
                    note="each {model: <cell>, wiring: <wiring>, size: <int >= 1>}") = None
    reproduce: Reproduce = None


# ----------------------------------------------------------------------------------- error text
def format_value(v: Any) -> str:
    """A value as an override would write it: 0, 1.5, nan, abc, [0.0, inf], null, true."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str) and (not v or v.strip() != v):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(format_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {format_value(x)}" for k, x in v.items()) + "}"
    return str(v)


def refuse(key: str, value: Any, allowed: str) -> None:
    """Raise the one-line error of a bad key."""
    raise UserError(f"config key {key}={format_value(value)}: {allowed}")


def _key(loc: tuple) -> str:
    out = ""
    for p in loc:
        if p == "[key]":
            continue
        if isinstance(p, int) and not out.endswith("presets"):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out


def _error_line(e: ValidationError) -> str:
    """The one line of the first error pydantic found (fields in schema order)."""
    first = e.errors()[0]
    loc = tuple(first["loc"])
    key, kind = _key(loc), first["type"]
    if kind == "extra_forbidden":
        return f"config key {key} is not in the schema (synbench/schema.py)"
    if kind == "missing":
        return f"config key {key} is missing"
    if kind == "synbench_leaf":
        return f"config key {key}={format_value(first['input'])}: {first['ctx']['allowed']}"
    if "[key]" in loc:
        return f"config key {key}: {format_value(loc[-2])} is not a valid key (must be an int >= 1)"
    if kind in ("model_type", "dict_type", "model_attributes_type"):
        return f"config key {key}={format_value(first['input'])}: must be a mapping of keys"
    return f"config key {key}={format_value(first.get('input'))}: {first['msg']}"


# ---------------------------------------------------------------------------------- rules across keys
def _episode_dt(c: dict) -> float:
    """Control step of the closed loop, s: sim.dt for VISTA, else roadsim.dt."""
    sim = c["sim"]
    return float(sim["dt"]) if sim["name"] == "vista" and sim.get("dt") else float(c["roadsim"]["dt"])


def episode_steps(c: dict) -> int:
    """Steps of a closed-loop episode (synbench.sim.spec.episode_steps on the container)."""
    sc = c["simulate"]
    if sc.get("steps"):
        return int(sc["steps"])
    return max(1, int(round(float(sc["seconds"]) / _episode_dt(c))))


def _spawn_limits(c: dict) -> list[tuple[str, float, str, str]]:
    """(key, value, bound text, bound) pairs of the spawn offsets that reach the crash boundary."""
    sc, sim = c["simulate"], c["sim"]
    if sim["name"] == "roadsim" or sim.get("road_width") is None:
        half, where = c["roadsim"]["crash"]["road_width_m"] / 2, "roadsim.crash.road_width_m / 2"
        head, hwhere = c["roadsim"]["crash"]["max_heading_rad"], "roadsim.crash.max_heading_rad"
    else:
        half, where = sim["road_width"] / 2, f"sim.road_width / 2 (sim={sim['name']})"
        head, hwhere = sim.get("max_heading_rad") or math.pi, f"sim.max_heading_rad (sim={sim['name']})"
    out = []
    if sc["spawn_lateral_m"] >= half:
        out.append(("simulate.spawn_lateral_m", sc["spawn_lateral_m"], f"{where} = {_num(float(half))} m", half))
    if sc["spawn_yaw_rad"] >= head:
        out.append(("simulate.spawn_yaw_rad", sc["spawn_yaw_rad"], f"{hwhere} = {_num(float(head))} rad", head))
    return out


def rule_spawn_in_lane(c: dict) -> None:
    """roadsim's spawns (simulate's with sim=roadsim, ingest's jitter) stay inside the crash boundary,
    else episodes start crashed. (In recorded worlds it is a warning, warnings_of: platform=small_robot's
    0.2 m lane with the default 0.3 m offset composes in tests/test_platform.py.)"""
    crash, ds = c["roadsim"]["crash"], c["roadsim"]["dataset"]
    if ds["lateral_jitter_m"] >= crash["road_width_m"] / 2:       # ingest's expert spawns (source=sim)
        refuse("roadsim.dataset.lateral_jitter_m", ds["lateral_jitter_m"],
               f"must be < roadsim.crash.road_width_m / 2 = {_num(crash['road_width_m'] / 2)} m "
               "(a car spawned there starts crashed)")
    if ds["yaw_jitter_rad"] >= crash["max_heading_rad"]:
        refuse("roadsim.dataset.yaw_jitter_rad", ds["yaw_jitter_rad"],
               f"must be < roadsim.crash.max_heading_rad = {_num(crash['max_heading_rad'])} rad "
               "(a car spawned there starts crashed)")
    if c["sim"]["name"] != "roadsim":
        return
    for key, value, where, _ in _spawn_limits(c):
        refuse(key, value, f"must be < {where} (a car spawned there starts crashed)")


def rule_saliency_clean_twin(c: dict) -> None:
    lv = c["saliency"]["noise_levels"]
    if 0.0 not in lv:
        refuse("saliency.noise_levels", lv, "must include 0.0 (the clean twin SSIM compares against)")


def _cell_has(name: str, attr: str, copy: tuple) -> bool:
    """Whether cell ``name`` is discrete / saturated: from the live registry once imported, else the copy."""
    cells = getattr(sys.modules.get("synbench.neurons.cells"), "CELLS", None)
    if cells is not None and name in cells:
        cls = cells.get(name)
        return bool(getattr(cls, "discrete", False)) if attr == "discrete" else hasattr(cls, attr)
    return name in copy


def rule_solver(c: dict) -> None:
    m = c["model"]
    if m["solver"] is None and not _cell_has(m["name"], "discrete", DISCRETE_CELLS):
        refuse("model.solver", None, f"must be one of {', '.join(SOLVERS)} for model.name={m['name']} "
                                     f"(null only for the discrete cells {', '.join(DISCRETE_CELLS)})")
    if m["solver"] == "saturated_euler" and not _cell_has(m["name"], "saturated", SATURATED_CELLS):
        refuse("model.solver", m["solver"], f"saturated_euler takes only {', '.join(SATURATED_CELLS)}, "
                                            f"not model.name={m['name']}")


def rule_ncp_presets(c: dict) -> None:
    w = c["wiring"]
    for size, p in (w.get("presets") or {}).items():
        k = f"wiring.presets.{size}"
        if p["inter"] + p["command"] + p["motor"] != size:
            refuse(f"{k}.inter", p["inter"], f"inter + command + motor = {p['inter'] + p['command'] + p['motor']} "
                                             f"must equal the preset's size {size}")
        for key, hi, what in (("sensory_fanout", p["inter"], "inter"), ("inter_fanout", p["command"], "command"),
                              ("motor_fanin", p["command"], "command"),
                              ("recurrent_command", p["command"] ** 2, "command squared")):
            if p[key] > hi:
                refuse(f"{k}.{key}", p[key], f"must be <= {k}.{what.split()[0]}{'^2' if 'squared' in what else ''} = {hi}")
    if w["name"] == "ncp" and w.get("presets") and c["size"] not in w["presets"]:
        refuse("size", c["size"], f"wiring=ncp has presets for sizes {', '.join(map(str, sorted(w['presets'])))} "
                                  "(add one under wiring.presets, or use wiring=fully|random)")


def rule_networks_sizes(c: dict) -> None:
    presets = None
    for n in c.get("networks") or []:
        if n["wiring"] == "ncp":
            if presets is None:
                from synbench.confdir import CONF_DIR
                from omegaconf import OmegaConf
                presets = {int(k) for k in OmegaConf.load(CONF_DIR / "wiring" / "ncp.yaml").presets}
            if n["size"] not in presets:
                refuse("networks", c["networks"], f"an ncp network has size {n['size']}: wiring=ncp has presets for "
                                                  f"sizes {', '.join(map(str, sorted(presets)))}")


def rule_roads(c: dict) -> None:
    r = c["roadsim"]["road"]
    if r["kappa_min"] > r["kappa_max"]:
        refuse("roadsim.road.kappa_min", r["kappa_min"], f"must be <= roadsim.road.kappa_max={_num(r['kappa_max'])}")
    if r["kappa_max"] * r["ramp_m"][1] / 2 + math.radians(r["max_heading_deg"]) >= math.pi / 2:
        refuse("roadsim.road.max_heading_deg", r["max_heading_deg"],
               "max_heading_deg + kappa_max * ramp_m[1] / 2 must stay below 90 deg (else a road may loop back)")
    if r["lead_in_m"] + r["end_margin_m"] >= r["length_m"]:
        refuse("roadsim.road.length_m", r["length_m"], "must exceed roadsim.road.lead_in_m + end_margin_m")


def rule_car_speed(c: dict) -> None:
    car = c["roadsim"]["car"]
    if car["speed_spread"] >= car["speed"]:
        refuse("roadsim.car.speed_spread", car["speed_spread"], f"must be < roadsim.car.speed={_num(car['speed'])} "
                                                                "(every episode's speed > 0)")


def rule_ingest_road_length(c: dict) -> None:
    """source=sim: each recorded episode must fit its road (synbench.data.sources.sim.read's check)."""
    if c["source"] != "sim":
        return
    rc = c["roadsim"]
    need = (rc["spawn"]["s_m"] + rc["dataset"]["frames"] * rc["dt"] * (rc["car"]["speed"] + rc["car"]["speed_spread"])
            + rc["road"]["end_margin_m"])
    if need > rc["road"]["length_m"]:
        refuse("roadsim.road.length_m", rc["road"]["length_m"],
               f"is too short for roadsim.dataset.frames={rc['dataset']['frames']} at this speed: episodes need "
               f"{need:.0f} m (spawn.s_m + frames * dt * (speed + speed_spread) + end_margin_m)")


def rule_data_camera(c: dict) -> None:
    cam = c["data"]["camera"]
    if cam["fy"] is not None and cam["fx"] is None:
        refuse("data.camera.fy", cam["fy"], "needs data.camera.fx (fy alone is never read: null fx comes from hfov_deg)")


def rule_train_windows(c: dict) -> None:
    """source=sim: a training window must fit in a recorded episode (synbench.training.train's check)."""
    if c["source"] == "sim" and c["train"]["seq_len"] > c["roadsim"]["dataset"]["frames"]:
        refuse("train.seq_len", c["train"]["seq_len"],
               f"must be <= roadsim.dataset.frames={c['roadsim']['dataset']['frames']} (no episode has that many frames)")


def rule_reproduce_vista(c: dict) -> None:
    rep, seeds = c.get("reproduce"), c.get("seeds")
    if not rep or seeds is None:
        return
    bad = [s for s in rep["vista"]["seeds"] if s not in seeds]
    if bad:
        refuse("reproduce.vista.seeds", rep["vista"]["seeds"],
               f"seed {bad[0]} is not among seeds={format_value(seeds)} (VISTA drives trained networks)")


def rule_experiment_name(c: dict) -> None:
    n = c.get("experiment_name")
    if n is not None and n not in _experiments():
        refuse("experiment_name", n, f"must name a preset: one of {', '.join(_experiments())}")


def rule_roadsim_seasons(c: dict) -> None:
    """roadsim draws only its own seasons' looks (a recording's season may be 'other')."""
    if c["sim"]["name"] == "roadsim":
        bad = [s for s in c["simulate"]["seasons"] if s not in ROADSIM_SEASONS]
        if bad:
            refuse("simulate.seasons", c["simulate"]["seasons"],
                   f"sim=roadsim drives {', '.join(ROADSIM_SEASONS)} only, not {bad[0]}")
    if c["saliency"]["source"] == "roadsim":
        bad = [s for s in c["saliency"]["seasons"] if s not in ROADSIM_SEASONS]
        if bad:
            refuse("saliency.seasons", c["saliency"]["seasons"],
                   f"saliency.source=roadsim draws {', '.join(ROADSIM_SEASONS)} only, not {bad[0]}")


#: every rule across keys, run in order after the leaves passed (each raises UserError via refuse)
RULES: list[Callable[[dict], None]] = [
    rule_solver, rule_ncp_presets, rule_networks_sizes, rule_roads, rule_car_speed, rule_ingest_road_length,
    rule_data_camera, rule_train_windows, rule_spawn_in_lane,
    rule_roadsim_seasons, rule_saliency_clean_twin, rule_reproduce_vista, rule_experiment_name,
]


def warnings_of(c: dict) -> list[str]:
    """Settings the code runs with though part of the result is meaningless: said (on stderr, by
    synbench.config.validate), not refused. A spawn offset at a recorded world's crash boundary
    (platform=small_robot's 0.2 m lane with simulate's 0.3 m). Not here, because the code already
    handles them: a figure episode that is not driven (stages/simulate.py warns and skips the
    figure) and a Lipschitz warm-up as long as a short episode (lipschitz_warm is NaN by definition,
    synbench.metrics.driving.lipschitz; the tests drive 2-6 step episodes with the default warm-up)."""
    out = []
    if c["sim"]["name"] != "roadsim":
        for key, value, where, _ in _spawn_limits(c):
            out.append(f"{key}={format_value(value)} reaches {where}: cars may spawn crashed")
    return out


# ------------------------------------------------------------------------------------------ check
def check(container: dict) -> dict:
    """Validate a resolved config container (no hydra: block) -> it, or raise the one-line UserError."""
    try:
        Config.model_validate(container)
    except ValidationError as e:
        raise UserError(_error_line(e)) from None
    for rule in RULES:
        rule(container)
    return container


def leaves(model: type[BaseModel] = Config, prefix: str = "") -> dict[str, Leaf | None]:
    """Every leaf key of the schema -> its Leaf ('wiring.presets.*.inter' for keys under a free mapping;
    a nested model that may be null, data.trace.margin, is listed too, with Leaf None)."""
    import typing
    out: dict[str, Leaf | None] = {}
    for fname, f in model.model_fields.items():
        key = f"{prefix}{fname}"
        ann = f.annotation
        spec = leaf_of(ann) or next((m for m in f.metadata if isinstance(m, Leaf)), None)
        if spec is not None:
            out[key] = spec
            continue
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        origin = typing.get_origin(ann)
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out.update(leaves(ann, key + "."))
        elif origin is dict:
            out.update(leaves(args[1], key + ".*."))
        elif args and isinstance(args[0], type) and issubclass(args[0], BaseModel):   # Optional[Model]
            out[key] = None
            out.update(leaves(args[0], key + "."))
        else:  # pragma: no cover
            raise TypeError(f"schema field {key}: no Leaf")
    return out
