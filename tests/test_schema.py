"""The config schema (synbench/schema.py, docs/decisions.md D33): YAML and schema agree, every shipped
option validates, and bad values drawn from the schema itself are refused in one line naming the key.

- every leaf key of every composed option has a schema field, every schema field is in some YAML,
  and every YAML leaf carries its one-line comment (the key's only description);
- the name sets the schema copies equal the code's registries;
- hypothesis draws, per leaf key, values outside its Leaf (out of range, NaN, inf, wrong type, a word
  for a number, empty, too long or reversed lists) and asserts check() refuses each with one line
  `config key <key>=...`; values drawn inside the Leaf pass it;
- the rules across keys refuse their combinations; settings that run partly NaN are warned about;
- the issue's settings are parsed by Hydra's override parser, a few go through compose, and a sample
  drawn by hypothesis goes through the real CLI (exit 2, one line on stderr, no traceback, nothing
  written); two good values run `synbench wiring` on experiment=smoke.

The counts (keys, values drawn, refusals) print at the end of the module (pytest -s).
"""
from __future__ import annotations

import copy
import math
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st
from omegaconf import OmegaConf

from synbench import schema
from synbench.config import CONF_DIR, compose, group_options
from synbench.errors import UserError
from synbench.schema import Leaf
from tests.conftest import run_cli

#: the groups with options beyond the presets' (roadsim/train/simulate/saliency options are the presets')
GROUPS = {"model": "ltc", "wiring": "ncp", "sim": "roadsim", "platform": "car", "data": "default"}
_OTHER = {g: [o for o in group_options(g) if o != d] for g, d in GROUPS.items()}
#: every option of every group composed (column i takes the i-th other option of each group), and the presets
COMBOS = ([[]] + [[f"experiment={e}"] for e in group_options("experiment") if e != "default"]
          + [[f"{g}={o[i]}" for g, o in _OTHER.items() if i < len(o)] for i in range(max(map(len, _OTHER.values())))])
COUNTS = {"keys": 0, "bad_drawn": 0, "refused": 0, "good_drawn": 0, "good_passed": 0, "cli_bad": 0, "cli_good": 0}


def _leaves(d, prefix=""):
    """Leaf keys of a plain container: lists, empty mappings and scalars are leaves."""
    if isinstance(d, dict) and d:
        for k, v in d.items():
            yield from _leaves(v, f"{prefix}{k}.")
    else:
        yield prefix[:-1], d


def _pattern(key: str) -> str:
    """wiring.presets.19.inter -> wiring.presets.*.inter (the schema's key of a free mapping)."""
    return re.sub(r"\.presets\.\d+\.", ".presets.*.", key)


@pytest.fixture(scope="module")
def composed() -> dict[str, dict]:
    """' '.join(overrides) -> resolved container (hydra: dropped) of every shipped option."""
    out = {}
    for combo in COMBOS:
        c = OmegaConf.to_container(compose(combo), resolve=True)
        c.pop("hydra", None)
        out[" ".join(combo)] = c
    return out


@pytest.fixture(scope="module")
def key_base(composed) -> dict[str, tuple[str, str]]:
    """Schema key -> (a composed option that has it, the real key in it)."""
    out = {}
    for name, c in composed.items():
        for k, _ in _leaves(c):
            out.setdefault(_pattern(k), (name, k))
    return out


@pytest.fixture(scope="module", autouse=True)
def report_counts():
    yield
    print(f"\ntest_schema counts: {COUNTS}")


# ------------------------------------------------------------------------------- YAML <-> schema
def test_every_yaml_leaf_has_a_schema_field_and_every_field_a_yaml_key(composed):
    fields = schema.leaves()
    yaml_keys = {_pattern(k) for c in composed.values() for k, _ in _leaves(c)}
    missing = sorted(k for k in yaml_keys if k not in fields)
    extra = sorted(k for k, spec in fields.items() if spec is not None and k not in yaml_keys)
    assert not missing, f"YAML keys without a schema field (add them to synbench/schema.py): {missing}"
    assert not extra, f"schema fields no YAML has: {extra}"


def test_every_shipped_option_and_preset_validates(composed):
    assert len(composed) == len(COMBOS)
    for name, c in composed.items():
        schema.check(copy.deepcopy(c))   # raises on a bad one (compose already ran it too)


def _yaml_leaf_lines(path: Path):
    """(dotted key, line) of every leaf in a YAML file (the defaults: list and list items skipped)."""
    lines = path.read_text().splitlines()
    stack: list[tuple[int, str]] = []
    for i, line in enumerate(lines):
        body = line.split("#", 1)[0].rstrip() if not re.match(r"^\s*#", line) else ""
        m = re.match(r"^(\s*)([\w.\-]+|\"[^\"]+\"):(.*)$", body)
        if not m:
            continue
        indent, key, rest = len(m.group(1)), m.group(2).strip('"'), m.group(3).strip()
        while stack and stack[-1][0] >= indent:
            stack.pop()
        dotted = ".".join([k for _, k in stack] + [key])
        if rest:
            yield dotted, line
            continue
        nxt = next((l for l in lines[i + 1:] if l.strip() and not l.strip().startswith("#")), "")
        if nxt.strip().startswith("-"):
            yield dotted, line             # a block list: one leaf, its comment on the key's line
        else:
            stack.append((indent, key))


def test_every_yaml_leaf_has_a_one_line_comment():
    bad = []
    n = 0
    for path in sorted(CONF_DIR.rglob("*.yaml")):
        if "hydra" in path.relative_to(CONF_DIR).parts:
            continue
        for key, line in _yaml_leaf_lines(path):
            if key.split(".")[0] in ("defaults", "hydra"):
                continue
            n += 1
            comment = line.split("#", 1)[1].strip() if "#" in line else ""
            if not comment:
                bad.append(f"{path.relative_to(CONF_DIR)}: {key}")
    assert n > 250
    assert not bad, f"YAML keys without their one-line comment: {bad}"


def test_name_copies_equal_the_code():
    """The schema copies the names that live in heavy modules; they must be the code's."""
    from synbench.data.readers_common import INTERPOLATIONS
    from synbench.data.sources import SOURCES
    from synbench.data.sources.udacity import CAMERAS
    from synbench.data.validate import SEASONS as DATA_SEASONS
    from synbench.jobs import STAGE_ORDER
    from synbench.metrics.activity import CONSTANT_POLICIES
    from synbench.metrics.openloop import WEIGHT_BY
    from synbench.neurons import CELLS, SOLVERS
    from synbench.neurons.cells import CONSTRAINTS
    from synbench.neurons.wirings import WIRINGS
    from synbench.perception.compiled import MODES
    from synbench.perception.precision import MEMORY_FORMATS, PRECISIONS
    from synbench.perception.visualbackprop import VARIANTS
    from synbench.metrics.seed_tests import INTERVALS
    from synbench.neurons import lrc
    from synbench.metrics.stats import ADJUSTMENTS
    from synbench.report.claims import CRASH_MODES
    from synbench.roadsim import SEASONS
    from synbench.sim.worlds import WORLDS
    from synbench.stages.augment import VIEWS
    from synbench.stages.saliency import FRAME_SOURCES
    from synbench.training import OUTPUT_SCALINGS
    import synbench.roadsim.road as road

    def builtin(reg):   # a test module may register a plugin (tests/test_simulate_loop.py: sim fake-test)
        return tuple(n for n in reg.names() if getattr(reg.get(n), "__module__", "").startswith("synbench."))

    assert schema.CELLS == builtin(CELLS) and schema.SOLVERS == builtin(SOLVERS)
    assert schema.DISCRETE_CELLS == tuple(c for c in builtin(CELLS) if CELLS.get(c).discrete)
    assert schema.SATURATED_CELLS == tuple(c for c in builtin(CELLS) if hasattr(CELLS.get(c), "saturated"))
    assert schema.WIRINGS == builtin(WIRINGS) and schema.WORLDS == builtin(WORLDS)
    assert schema.VARIANTS == builtin(VARIANTS) and schema.FRAME_SOURCES == builtin(FRAME_SOURCES)
    assert schema.SOURCES == tuple(sorted(SOURCES)) and schema.CRASH_MODES == tuple(CRASH_MODES)
    assert schema.ADJUSTMENTS == tuple(ADJUSTMENTS) and schema.INTERVALS == tuple(INTERVALS)
    assert schema.ELASTANCES == tuple(lrc.ELASTANCES) and schema.LRC_UPDATES == tuple(lrc.UPDATES)
    assert schema.INTERPOLATIONS == tuple(INTERPOLATIONS) and schema.CAMERAS == tuple(CAMERAS)
    assert schema.ROADSIM_SEASONS == tuple(SEASONS) and schema.DATA_SEASONS == tuple(DATA_SEASONS)
    assert schema.SPLITS == tuple(road.SPLITS) and schema.STAGE_ORDER == tuple(STAGE_ORDER)
    assert schema.CONSTANT_POLICIES == tuple(CONSTANT_POLICIES) and schema.WEIGHT_BY == tuple(WEIGHT_BY)
    assert schema.CONSTRAINTS == tuple(CONSTRAINTS) and schema.OUTPUT_SCALINGS == tuple(OUTPUT_SCALINGS)
    assert schema.AUTO_TRUE_FALSE == tuple(MODES) and schema.GPL_VIEWS == tuple(VIEWS)
    assert schema.PRECISIONS == tuple(PRECISIONS) and schema.MEMORY_FORMATS == tuple(MEMORY_FORMATS)
    from synbench.stages.stress import FOG, NOISE
    from synbench.perception.corruptions import FAMILIES
    from synbench.roadsim.looks import UNSEEN_LOOKS
    assert schema.STRESS_FAMILIES == (NOISE, FOG, *FAMILIES) and schema.UNSEEN_LOOKS == tuple(UNSEEN_LOOKS)


# ------------------------------------------------------------------------- values drawn from a Leaf
WORDS = st.sampled_from(["abc", "bogus", "1x", "none", "NaN-ish"])


def _num_bad(spec: Leaf, integer: bool):
    out = [WORDS, st.just(True), st.just([1]), st.just(float("nan")), st.just(float("inf")), st.just(-math.inf)]
    if integer:
        out.append(st.just(1.5))
    lo = spec.ge if spec.ge is not None else spec.gt
    hi = spec.le if spec.le is not None else spec.lt
    step = 1 if integer else 1e-9
    if lo is not None:
        below = lo - step if spec.ge is not None else lo
        out.append(st.integers(max_value=int(math.floor(below))) if integer else
                   st.floats(max_value=below, min_value=below - 1e6, allow_nan=False))
    if hi is not None:
        above = hi + step if spec.le is not None else hi
        out.append(st.integers(min_value=int(math.ceil(above))) if integer else
                   st.floats(min_value=above, max_value=above + 1e6, allow_nan=False))
    return out


def bad_values(spec: Leaf, default):
    """A strategy of values spec refuses."""
    k = spec.kind
    s = []
    if not spec.null:
        s.append(st.just(None))
    if k in ("int", "float"):
        s += _num_bad(spec, k == "int")
        if spec.extra is not None:                     # a sign: 1 or -1
            s.append(st.just(0.5))
    elif k == "bool":
        s += [st.just(0), st.just(1), WORDS, st.just([True]), st.just(0.5)]
    elif k == "str":
        s += [st.integers(), st.just([default]), st.just(1.5)]
        if spec.bools is False:
            s.append(st.just(True))
        if spec.min_len:
            s.append(st.just(""))
        if spec.pattern:
            s.append(st.just("a/b"))
    elif k == "name":
        s += [st.just("bogus_name"), st.integers(), st.just(list(spec.names[:1])), st.just(2.5)]
        if not spec.bools:
            s.append(st.just(True))
    elif k == "list":
        s += [st.integers(), WORDS, st.just({"a": 1})]
        if spec.min_len:
            s.append(st.just([]))
        if spec.max_len is not None:
            item = (default or [None])[0] if isinstance(default, list) and default else 1
            s.append(st.just([item] * (spec.max_len + 1)))
        if spec.item is not None:
            s.append(st.builds(lambda v: [v], bad_values(spec.item, None)))
            if spec.distinct and isinstance(default, list) and default:
                s.append(st.just([default[0], default[0]]))
        if spec.extra is not None and isinstance(default, list) and default and isinstance(default[0], dict):
            s.append(st.just([{**default[0], "model": "bogus"}]))
            s.append(st.just([{**default[0], "size": 0}]))
        if spec.extra is not None and spec.min_len == 4:
            s.append(st.just([5, 0, 1, 1]))                        # crop: x0 >= x1
    elif k == "pair":
        s += [st.integers(), WORDS, st.just([]), st.just([1]), st.just([0.1, 0.2, 0.3]),
              st.builds(lambda v: [v, v], bad_values(spec.item, None))]
        if isinstance(default, list) and len(default) == 2 and default[0] != default[1]:
            s.append(st.just([default[1], default[0]]))            # reversed
        if spec.lo_lt_hi and isinstance(default, list):
            s.append(st.just([default[0], default[0]]))            # lo == hi
    elif k == "dict":
        s += [st.integers(), WORDS, st.just([1])]
    return st.one_of(s)


def good_values(spec: Leaf, default):
    """A strategy of values spec accepts (near the shipped default, where the range allows)."""
    k = spec.kind
    s = [st.just(default)]
    if spec.null:
        s.append(st.just(None))
    if k == "int":
        lo = spec.ge if spec.ge is not None else (spec.gt + 1 if spec.gt is not None else -10**6)
        hi = spec.le if spec.le is not None else (spec.lt - 1 if spec.lt is not None else 10**6)
        s.append(st.integers(min_value=int(lo), max_value=int(hi)))
    elif k == "float":
        lo = spec.ge if spec.ge is not None else spec.gt if spec.gt is not None else -1e6
        hi = spec.le if spec.le is not None else spec.lt if spec.lt is not None else 1e6
        s.append(st.floats(min_value=lo, max_value=hi, exclude_min=spec.ge is None, exclude_max=spec.le is None,
                           allow_nan=False, allow_infinity=False))
    elif k == "bool":
        s.append(st.booleans())
    elif k == "name":
        s.append(st.sampled_from(spec.names))
    elif k == "list" and spec.item is not None and spec.item.kind == "name" and not spec.min_len:
        s.append(st.lists(st.sampled_from(spec.item.names), unique=True, max_size=spec.max_len))
    elif k == "pair":
        lo = spec.item.ge if spec.item.ge is not None else spec.item.gt or 0.0
        hi = spec.item.le if spec.item.le is not None else 1e3
        s.append(st.tuples(st.floats(lo, hi, exclude_min=spec.item.gt is not None, allow_nan=False),
                           st.floats(lo, hi, exclude_min=spec.item.gt is not None, allow_nan=False))
                 .filter(lambda t: t[0] < t[1]).map(sorted))
    return st.one_of(s).filter(spec.ok)


def _set(c: dict, key: str, value):
    parts = key.split(".")
    cur = c
    for p in parts[:-1]:
        cur = cur[int(p) if p.isdigit() and int(p) in cur else p]
    cur[int(parts[-1]) if parts[-1].isdigit() and int(parts[-1]) in cur else parts[-1]] = value


def _get(c: dict, key: str):
    cur = c
    for p in key.split("."):
        cur = cur[int(p) if p.isdigit() and int(p) in cur else p]
    return cur


LEAF_KEYS = sorted(k for k, spec in schema.leaves().items() if spec is not None)


def assert_refused(c: dict, key: str, value) -> str:
    with pytest.raises(UserError) as e:
        schema.check(c)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"config key {key}") or msg.startswith(f"config key {key.split('[')[0]}"), \
        f"{key}={value!r}: refused as {msg!r}"
    return msg


@pytest.mark.parametrize("key", LEAF_KEYS)
def test_every_leaf_refuses_bad_values_in_one_line_and_passes_good_ones(key, composed, key_base):
    """hypothesis, per leaf key: values outside its Leaf -> UserError `config key <key>=<value>: must be ...`;
    values inside it pass its check (a rule across keys may still refuse a combination: then the line
    names the rule's condition, never this key's type or range)."""
    spec = schema.leaves()[key]
    base_name, real = key_base[key]
    base = composed[base_name]
    default = _get(base, real)
    COUNTS["keys"] += 1
    opts = dict(deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))

    @settings(max_examples=7, **opts)
    @given(bad_values(spec, default))
    def bad(value):
        if spec.ok(value):            # e.g. a drawn list that happens to be allowed: nothing to refuse
            return
        COUNTS["bad_drawn"] += 1
        c = copy.deepcopy(base)
        _set(c, real, value)
        assert_refused(c, real, value)
        COUNTS["refused"] += 1

    @settings(max_examples=2, **opts)
    @given(good_values(spec, default))
    def good(value):
        COUNTS["good_drawn"] += 1
        c = copy.deepcopy(base)
        _set(c, real, value)
        try:
            schema.check(c)
            COUNTS["good_passed"] += 1
        except UserError as e:
            assert spec.describe() not in str(e), f"{real}={value!r} is in range but refused: {e}"

    bad()
    good()


# ------------------------------------------------------------------------------- rules across keys
RULE_CASES = [  # ({key: value} set on the default config, key the line names, words in it)
    ({"model.solver": None}, "model.solver", "null only for the discrete cells"),
    ({"model.solver": "saturated_euler"}, "model.solver", "sctrnn, sltc"),
    ({"wiring.presets.19.inter": 11}, "wiring.presets.19.inter", "must equal the preset's size 19"),
    ({"wiring.presets.19.sensory_fanout": 13}, "wiring.presets.19.sensory_fanout", "<= wiring.presets.19.inter"),
    ({"size": 20}, "size", "presets for sizes 19, 64"),
    ({"networks": [{"model": "ltc", "wiring": "ncp", "size": 20}]}, "networks", "size 20"),
    ({"roadsim.road.kappa_min": 0.1}, "roadsim.road.kappa_min", "kappa_max"),
    ({"roadsim.road.max_heading_deg": 89.9}, "roadsim.road.max_heading_deg", "below 90 deg"),
    ({"roadsim.road.length_m": 80.0}, "roadsim.road.length_m", "lead_in_m + end_margin_m"),
    ({"roadsim.car.speed_spread": 12.0}, "roadsim.car.speed_spread", "roadsim.car.speed=12.0"),
    ({"roadsim.dataset.frames": 5000}, "roadsim.road.length_m", "too short for roadsim.dataset.frames=5000"),
    ({"data.camera.fy": 500.0}, "data.camera.fy", "needs data.camera.fx"),
    ({"train.seq_len": 251}, "train.seq_len", "roadsim.dataset.frames=250"),
    ({"simulate.spawn_lateral_m": 2.0}, "simulate.spawn_lateral_m", "roadsim.crash.road_width_m / 2 = 2.0 m"),
    ({"simulate.spawn_yaw_rad": 0.5}, "simulate.spawn_yaw_rad", "roadsim.crash.max_heading_rad"),
    ({"roadsim.dataset.lateral_jitter_m": 2.5}, "roadsim.dataset.lateral_jitter_m", "road_width_m / 2 = 2.0 m"),
    ({"simulate.seasons": ["other"]}, "simulate.seasons", "sim=roadsim drives summer, winter only"),
    ({"saliency.seasons": ["other"]}, "saliency.seasons", "saliency.source=roadsim"),
    ({"saliency.noise_levels": [0.1, 0.2]}, "saliency.noise_levels", "must include 0.0"),
    ({"reproduce.vista.seeds": [0, 7]}, "reproduce.vista.seeds", "seed 7 is not among seeds"),
    ({"experiment_name": "huge"}, "experiment_name", "default, lineage, paper, replication, smoke"),
]


def test_rules_across_keys_refuse_in_one_line(composed):
    assert {r.__name__ for r in schema.RULES} >= {"rule_solver", "rule_ncp_presets", "rule_spawn_in_lane"}
    for change, key, words in RULE_CASES:
        c = copy.deepcopy(composed[""])
        for k, v in change.items():
            _set(c, k, v)
        msg = assert_refused(c, key, change)
        assert words in msg, msg
    schema.check(copy.deepcopy(composed[""]))


def test_settings_the_code_runs_with_are_warned_or_left_to_it(composed):
    c = copy.deepcopy(composed[""])
    _set(c, "simulate.steps", 5)                 # lipschitz_warm is NaN (lipschitz of < 2 steps): allowed
    _set(c, "simulate.figure_episode", 30)       # stages/simulate.py skips the figure with a warning
    schema.check(c)
    assert not schema.warnings_of(c)
    c = copy.deepcopy(composed[""])
    _set(c, "sim", {**composed[next(k for k in composed if "sim=replay" in k)]["sim"], "road_width": 0.2})
    schema.check(c)
    assert any("simulate.spawn_lateral_m=0.3 reaches sim.road_width / 2" in w for w in schema.warnings_of(c))


# --------------------------------------------------------------------------- through Hydra and the CLI
def _override(key: str, v) -> str:
    return f"{key}={schema.format_value(v).replace(' ', '')}"


HYDRA_SAMPLE = [  # (override, key the line names)
    ("simulate.episodes=0", "simulate.episodes"), ("simulate.seconds=nan", "simulate.seconds"),
    ("simulate.spawn_lateral_m=nan", "simulate.spawn_lateral_m"), ("seed=-1", "seed"), ("threads=abc", "threads"),
    ("train.epochs=0", "train.epochs"), ("train.batch_size=0", "train.batch_size"), ("train.lr=-1", "train.lr"),
    ("train.photometric.contrast=[1.4,0.6]", "train.photometric.contrast"), ("train.val_batch=0", "train.val_batch"),
    ("train.head.layers=[[24,0,2]]", "train.head.layers"), ("simulate.seconds=-5", "simulate.seconds"),
    ("simulate.steps=0", "simulate.steps"), ("simulate.noise_levels=[inf]", "simulate.noise_levels"),
    ("simulate.noise_levels=[nan]", "simulate.noise_levels"), ("train.batch_size=-1", "train.batch_size"),
    ("train.label_scale=0", "train.label_scale"), ("train.wmse_alpha=nan", "train.wmse_alpha"),
    ("train.label_quantiles=[0.9,0.1]", "train.label_quantiles"), ("train.lr=[1]", "train.lr"),
    ("simulate.noise_levels=5", "simulate.noise_levels"), ("simulate.noise_parameter=bogus", "simulate.noise_parameter"),
    ("train.output_fill=2", "train.output_fill"), ("model.ode_unfolds=0", "model.ode_unfolds"), ("device=tpu", "device"),
    ("simulate.spawn_lateral_m=2.5", "simulate.spawn_lateral_m"),
    ("reproduce.vista.seeds=[7]", "reproduce.vista.seeds"), ("seed=4294967296", "seed"),
]


def test_the_issues_settings_are_refused(composed):
    """The issue's settings, each value parsed by Hydra's override parser as the CLI parses it."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    for override, key in HYDRA_SAMPLE:
        c = copy.deepcopy(composed[""])
        ov = parser.parse_override(override)
        value = ov.value()
        _set(c, ov.key_or_group, OmegaConf.to_container(OmegaConf.create({"v": value}))["v"])
        msg = assert_refused(c, key, value)
        assert msg.startswith(f"config key {key}="), (override, msg)


@pytest.mark.parametrize("override, key", [HYDRA_SAMPLE[i] for i in (1, 4, 8, 13)])
def test_compose_refuses_with_the_key(override, key):
    """Through compose itself: override grammar, interpolation, then the schema."""
    with pytest.raises(UserError) as e:
        compose([override])
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"config key {key}="), msg


def test_a_bad_env_value_of_threads_is_one_line(monkeypatch):
    for env, needles in (("abc", ["config key threads=abc:", "SYNBENCH_THREADS"]),
                         ("1.5", ["config key threads=1.5:"]),
                         ("[1", ["config key threads:", "SYNBENCH_THREADS"])):
        monkeypatch.setenv("SYNBENCH_THREADS", env)
        with pytest.raises(UserError) as e:
            compose([])
        msg = str(e.value)
        assert "\n" not in msg and all(n in msg for n in needles), msg


CLI_KEYS = ["simulate.episodes", "simulate.seconds", "simulate.noise_levels", "train.batch_size", "train.lr",
            "train.label_quantiles", "seed", "threads", "train.head.layers", "model.ode_unfolds"]


def _cli_sample():
    """~10 (stage, override) pairs drawn by hypothesis with a fixed seed from the schema's Leaves."""
    leaves = schema.leaves()
    defaults = OmegaConf.to_container(compose(["experiment=smoke"]), resolve=True)
    out = []
    for i, key in enumerate(CLI_KEYS):
        strat = bad_values(leaves[key], _get(defaults, key)).filter(lambda v, s=leaves[key]: not s.ok(v))
        strat = strat.filter(lambda v: not (isinstance(v, str) and v.lower() in ("null", "none", "true", "false")))
        found = []

        @settings(max_examples=25, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(strat)
        def draw(v):
            found.append(v)

        draw()
        found = [v for v in found if v is not None] or found     # null is the simplest draw: take others
        found = [found[(7 * i + 3) % len(found)]]
        stage = "train" if key.startswith(("train.", "model.")) else "simulate"
        out.append((stage, _override(key, found[0]), key))
    return out


@pytest.mark.slow
def test_bad_values_through_the_cli_exit_2_in_one_line(tmp_path):
    for stage, override, key in _cli_sample():
        root = tmp_path / key
        root.mkdir()
        r = run_cli(stage, "experiment=smoke", override, f"root={root}")
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        assert r.returncode == 2, (override, r.returncode, r.stderr[-2000:])
        assert len(lines) == 1 and lines[0].startswith(f"error: config key {key}"), (override, r.stderr)
        assert "Traceback" not in r.stderr + r.stdout
        assert not any(root.iterdir()), f"{override}: wrote {list(root.iterdir())}"
        COUNTS["cli_bad"] += 1


@pytest.mark.slow
@settings(max_examples=1, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
@given(unfolds=good_values(schema.leaves()["model.ode_unfolds"], 6).filter(lambda v: v <= 12),
       density=good_values(schema.leaves()["wiring.density"], 0.25))
@example(unfolds=1, density=1.0)
def test_good_values_run(unfolds, density, tmp_path_factory):
    """Values drawn inside the schema run: `synbench wiring` on experiment=smoke (a few seconds)."""
    root = tmp_path_factory.mktemp("good")
    r = run_cli("wiring", "experiment=smoke", "model=ctrnn", f"model.ode_unfolds={unfolds}", "wiring=random",
                f"wiring.density={density!r}", f"root={root}")
    assert r.returncode == 0, r.stderr[-2000:]
    COUNTS["cli_good"] += 1
