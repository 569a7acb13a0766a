"""Fuzzing the loaders (issue 12): field files, params files, ``--set`` items, calibration files.

Every input is either accepted or refused with the loader's documented error (FieldError for
field files, ParamError otherwise), within a second: never another exception, never a hang.
Fixed seeds (``derandomize``), bounded examples; the long run is benchmarks/fuzz_loaders.py.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("hypothesis", reason="not installed: pip install -r requirements.txt")

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from loader_fuzz_inputs import (
    CONDITION_KEYS,
    FIELD_KEYS,
    NASTY_SCALARS,
    NASTY_TOKENS,
    dump,
    load,
    random_input,
)

from lettuce_harvester.params import ParamError, parse_yaml
from lettuce_harvester.sim.field import Field, FieldError, field_from_dict


def fuzz(examples: int) -> settings:
    """Deterministic, bounded, no per-example deadline (the time check is ours, below)."""
    return settings(derandomize=True, max_examples=examples, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz_loaders")


def _timed_load(kind: str, name: str, content: Any, work: Path) -> bool:
    t0 = time.perf_counter()
    accepted = load(kind, name, content, work)
    assert time.perf_counter() - t0 < 2.0, f"{kind} input took {time.perf_counter() - t0} s"
    return accepted


# ------------------------------------------------------------------- structured documents

numbers = st.one_of(st.integers(-10, 10), st.floats(allow_nan=True, allow_infinity=True),
                    st.integers(min_value=2**1024, max_value=10**400), st.just(-(10**400)),
                    st.sampled_from(["1e6", "1e-3", "1e400", ".inf", "-2.5E+1", "abc"]))
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=12),
                    st.sampled_from([s for s in NASTY_SCALARS if not isinstance(s, float)]))
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4)
    | st.dictionaries(st.sampled_from(FIELD_KEYS + CONDITION_KEYS + ("x", "mpc")) | st.text(
        max_size=6), inner, max_size=4),
    max_leaves=12)
points = st.lists(st.lists(numbers, min_size=1, max_size=3), max_size=5) | values
field_docs = st.fixed_dictionaries({}, optional={
    "lettuce": points, "weeds": points, "start": st.lists(numbers, max_size=4) | values,
    "name": values,
    "conditions": st.dictionaries(st.sampled_from(CONDITION_KEYS + ("wind",)),
                                  numbers | st.lists(numbers, max_size=3) | values, max_size=5)
    | values,
    "rows": values,
})


@fuzz(200)
@given(doc=field_docs)
def test_field_documents(doc: dict[str, Any]) -> None:
    """Schema-shaped field documents with arbitrary values: a Field or a FieldError."""
    try:
        fld = field_from_dict(doc, "row.yaml")
    except FieldError as exc:
        assert str(exc).startswith("row.yaml: ") and len(str(exc)) < 1000
        return
    assert isinstance(fld, Field) and len(fld.lettuce) >= 1
    assert all(math.isfinite(v) for v in fld.lettuce.ravel())
    assert 0.0 <= fld.conditions.actuator_latency <= 2.0


@fuzz(80)
@given(doc=field_docs)
def test_field_documents_through_a_file(doc: dict[str, Any], work: Path) -> None:
    _timed_load("field", "doc.yaml", dump(doc), work)


YAMLISH = "".join(sorted(set("[]{}:,-&*!|>'\"#%@`?<~ \n\t0123456789.eE+_/abxyz")))


@fuzz(120)
@given(text=st.text(alphabet=YAMLISH, max_size=200)
       | st.lists(st.sampled_from(NASTY_TOKENS + FIELD_KEYS), max_size=20).map("".join))
def test_yamlish_text(text: str, work: Path) -> None:
    """Arbitrary YAML-ish text, as a field file, a params file and a calibration file."""
    _timed_load("field", "soup.yaml", text, work)
    _timed_load("params", "mpc.yaml", text, work)
    _timed_load("calibration", "camera_info.yaml", text, work)


@fuzz(150)
@given(text=st.text(alphabet=YAMLISH, max_size=120))
def test_parse_yaml_raises_only_param_error(text: str) -> None:
    try:
        parse_yaml(text, "x.yaml")
    except ParamError as exc:
        assert str(exc).startswith("x.yaml: not valid YAML") and "\n" not in str(exc)


# --------------------------------------------------- mutations of the real config files


@pytest.mark.parametrize("kind, examples", [("field", 200), ("params", 200), ("set", 150),
                                            ("calibration", 150)])
def test_mutations_of_real_files(kind: str, examples: int, work: Path) -> None:
    """Mutated config/fields/*.yaml, config/*.yaml, --set items, calibration files."""

    @fuzz(examples)
    @given(rng=st.randoms(use_true_random=False))
    def run(rng: Any) -> None:
        name, content = random_input(rng, kind)
        _timed_load(kind, name, content, work)

    run()


def test_real_files_are_accepted(work: Path) -> None:
    """The generators start from files the loaders accept (else every mutation is refused)."""
    from loader_fuzz_inputs import CAMERA_INFO, FIELD_FILES, OPENCV_CALIBRATION, PARAMS_FILES

    for p in FIELD_FILES:
        assert load("field", p.name, p.read_text(), work)
    for p in PARAMS_FILES:
        assert load("params", p.name, p.read_text(), work), p.name
    assert load("calibration", "opencv.yaml", OPENCV_CALIBRATION, work)
    assert load("calibration", "camera_info.yaml", CAMERA_INFO, work)
    assert load("set", "--set", ["mpc.switch_penalty=1e1", "mpc.horizon_steps=10"], work)
