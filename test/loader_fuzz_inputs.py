"""Bad inputs for the loaders' fuzzing (test_fuzz_loaders.py, benchmarks/fuzz_loaders.py).

Four kinds of input, each generated from a ``random.Random`` so both the hypothesis suite (which
hands in a controlled ``Random``) and the long benchmark (a seeded one) use the same generators:

* ``field``: field files: schema-shaped documents with random values, token soup, and
  mutations of ``config/fields/*.yaml`` (text and byte level);
* ``params``: ROS 2 params files: mutations of ``config/*.yaml``, fed to every loader of that
  file (controller, simulator, CAN bridge and ECU, camera + detector, the nodes' launch check);
* ``set``: ``--set key=value`` items with random keys and YAML values;
* ``calibration``: OpenCV ``%YAML:1.0`` and camera_info files, mutated.

``load(kind, data, workdir)`` feeds one input to its loaders and returns True (accepted) or
False (refused with the loader's documented error: ParamError, FieldError for field files).
Any other exception is a crash and propagates.
"""

from __future__ import annotations

import copy
import functools
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
KINDS = ("field", "params", "set", "calibration")

FIELD_FILES = sorted((CONFIG / "fields").glob("*.yaml"))
PARAMS_FILES = sorted(p for p in CONFIG.glob("*.yaml"))

OPENCV_CALIBRATION = """%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 612.5, 0., 318.2, 0., 611.0, 242.7, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.12, 0.03, 5.0e-04, -4.0e-04, 1.0e-03 ]
"""
CAMERA_INFO = """image_width: 1280
image_height: 960
camera_name: front
camera_matrix: {rows: 3, cols: 3, data: [1260, 0, 639.5, 0, 1260, 479.5, 0, 0, 1]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0.01, 0, 0, 0, 0]}
"""

FIELD_KEYS = ("start", "lettuce", "weeds", "conditions", "name")
CONDITION_KEYS = ("detection_noise", "false_positive_rate", "slip", "slip_period",
                  "actuator_latency")

#: Scalars that broke, or could break, a loader: beyond a float, not finite, YAML 1.1 oddities.
NASTY_SCALARS: tuple[Any, ...] = (
    None, True, False, 0, -0.0, 1, -1, 2**31, 2**63, 10**400, -(10**400), 1e308, -1e308,
    5e-324, float("nan"), float("inf"), float("-inf"), "", "1e6", "1e400", "-1E-3", ".inf",
    ".nan", "NaN", "~", "null", "yes", "0x1F", "0o17", "1_000", "1:30", "2024-13-01",
    "/**", "ros__parameters", "use_sim_time", "*a", "&a", "\u00e9", "x" * 300,
)
#: Text spliced into documents: YAML syntax, anchors, tags, directives, control characters.
NASTY_TOKENS: tuple[str, ...] = (
    ":", ": ", "- ", "-", "[", "]", "{", "}", ",", "? ", "&a ", "*a", "*b", "&b [*a, *a] ",
    "!!str ", "!!int ", "!!float ", "!!binary ", "!!python/object:os.system ", "!!set ",
    "!!omap ", "<<: ", "<<: *a", "|", ">", "#", "'", '"', "\\", "\t", "\n", "\r\n", "  ",
    "%YAML 1.1\n", "%YAML:1.0\n", "---\n", "...\n", "\x00", "\x07", "\ufeff", "\u2028",
    ".inf", ".nan", "1e400", "1" + "0" * 400, "1" + "0" * 5000, "~", "null", "2024-13-01",
    "[" * 70, "{a: " * 70, "/**:\n  ros__parameters:\n    use_sim_time: true\n",
)


def bomb_text(levels: int = 9) -> str:
    """A "billion laughs" document body: anchors a0..a{levels-1}, nine aliases each."""
    lines = ['b0: &b0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"b{i}: &b{i} [" + ", ".join([f"*b{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- random values


def random_scalar(rng: random.Random) -> Any:
    """A nasty scalar, a plain number or a short random string."""
    roll = rng.random()
    if roll < 0.4:
        return rng.choice(NASTY_SCALARS)
    if roll < 0.6:
        return rng.uniform(-5.0, 5.0)
    if roll < 0.75:
        return rng.randint(-3, 40)
    if roll < 0.85:
        return rng.choice((-1, 1)) * 10 ** rng.randint(10, 420)
    alphabet = "abcxyz019.-+e_/ :#"
    return "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 12)))


def random_value(rng: random.Random, depth: int = 0) -> Any:
    """Any YAML-representable value: scalars, lists, mappings (keys from our schemas too)."""
    roll = rng.random()
    if depth >= 4 or roll < 0.55:
        return random_scalar(rng)
    if roll < 0.8:
        return [random_value(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    keys = FIELD_KEYS + CONDITION_KEYS + ("mpc", "horizon_steps", "ros__parameters", "x", 1)
    return {rng.choice(keys): random_value(rng, depth + 1) for _ in range(rng.randint(0, 4))}


def perturb(rng: random.Random, tree: Any, rate: float = 0.15) -> Any:
    """A copy of a parsed document with some subtrees replaced, dropped, added or wrapped."""
    if rng.random() < rate:
        choice = rng.random()
        if choice < 0.6:
            return random_value(rng)
        if choice < 0.8:
            return [tree]
        return {"x": tree}
    if isinstance(tree, dict):
        out = {}
        for k, v in tree.items():
            if rng.random() < rate / 3:
                continue  # drop the key
            out[k] = perturb(rng, v, rate)
        if rng.random() < rate / 3:
            out[rng.choice(FIELD_KEYS + CONDITION_KEYS + ("extra",))] = random_value(rng)
        return out
    if isinstance(tree, list):
        out_list = [perturb(rng, v, rate) for v in tree if rng.random() > rate / 4]
        if rng.random() < rate / 3:
            out_list.insert(rng.randint(0, len(out_list)), random_value(rng))
        return out_list
    return tree


_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def dump(tree: Any) -> str:
    """A value as YAML text (safe_dump of everything random_value makes)."""
    return yaml.dump(tree, Dumper=_DUMPER, sort_keys=False, allow_unicode=True)


# ----------------------------------------------------------------------------- text mutations


def mutate_text(rng: random.Random, text: str, rounds: int | None = None) -> str:
    """Splice tokens in, delete, duplicate, swap lines, re-indent, replace numbers, truncate."""
    for _ in range(rounds if rounds is not None else rng.randint(1, 4)):
        n = len(text)
        op = rng.randrange(8)
        i = rng.randint(0, n)
        j = min(n, i + rng.randint(1, 40))
        if op == 0:
            text = text[:i] + rng.choice(NASTY_TOKENS) + text[i:]
        elif op == 1:
            text = text[:i] + text[j:]
        elif op == 2:
            text = text[:j] + text[i:j] + text[j:]
        elif op == 3:
            lines = text.split("\n")
            a, b = rng.randrange(len(lines)), rng.randrange(len(lines))
            lines[a], lines[b] = lines[b], lines[a]
            text = "\n".join(lines)
        elif op == 4:
            lines = text.split("\n")
            a = rng.randrange(len(lines))
            lines[a] = " " * rng.randint(0, 8) + lines[a].lstrip()
            text = "\n".join(lines)
        elif op == 5:  # a number (or any word) replaced by a nasty scalar's text
            words = [k for k, c in enumerate(text) if c in "0123456789"]
            if words:
                k = rng.choice(words)
                text = text[:k] + str(rng.choice(NASTY_SCALARS)) + text[k + 1:]
        elif op == 6:
            text = text[:i]
        else:
            text = text + rng.choice(("\n" + bomb_text(), "\nz: " + "[" * 200, "\n" +
                                      rng.choice(NASTY_TOKENS)))
    return text


def mutate_bytes(rng: random.Random, data: bytes) -> bytes:
    """Flip, insert or delete a few bytes (invalid UTF-8, NUL, binary)."""
    buf = bytearray(data)
    for _ in range(rng.randint(1, 6)):
        if not buf:
            buf.append(rng.randrange(256))
            continue
        k = rng.randrange(len(buf))
        op = rng.randrange(3)
        if op == 0:
            buf[k] ^= 1 << rng.randrange(8)
        elif op == 1:
            buf.insert(k, rng.randrange(256))
        else:
            del buf[k]
    return bytes(buf)


def token_soup(rng: random.Random) -> str:
    """An arbitrary YAML-ish document: tokens, words and numbers strung together."""
    parts = []
    for _ in range(rng.randint(1, 40)):
        roll = rng.random()
        if roll < 0.5:
            parts.append(rng.choice(NASTY_TOKENS))
        elif roll < 0.8:
            parts.append(rng.choice(FIELD_KEYS + CONDITION_KEYS + ("mpc_controller",)))
        else:
            parts.append(str(random_scalar(rng)))
    return "".join(parts)


# -------------------------------------------------------------------------------- documents


@functools.cache
def _base_texts(kind: str) -> list[tuple[str, str]]:
    """(file name, text) of the real files an input of ``kind`` is made from."""
    if kind == "field":
        return [(p.name, p.read_text()) for p in FIELD_FILES]
    if kind == "params":
        return [(p.name, p.read_text()) for p in PARAMS_FILES]
    if kind == "calibration":
        return [("opencv.yaml", OPENCV_CALIBRATION), ("camera_info.yaml", CAMERA_INFO)]
    raise ValueError(kind)


def random_input(rng: random.Random, kind: str) -> tuple[str, str | bytes | list[str]]:
    """One input: (base file name, content). For ``set``: ("--set", [items])."""
    if kind == "set":
        return "--set", random_set_items(rng)
    name, text = rng.choice(_base_texts(kind))
    roll = rng.random()
    if roll < 0.3 and name != "opencv.yaml":  # OpenCV's YAML is not YAML 1.1: text only
        content: str | bytes = dump(perturb(rng, _parsed(name, text)))
    elif roll < 0.75:
        content = mutate_text(rng, text)
    elif roll < 0.9:
        content = mutate_bytes(rng, text.encode())
    elif kind == "field":
        content = dump(random_field_doc(rng)) if rng.random() < 0.5 else token_soup(rng)
    else:
        content = token_soup(rng)
    return name, content


def _parsed(name: str, text: str) -> Any:
    """A fresh copy of a base file's document (parsed once)."""
    return copy.deepcopy(_parse_once(name, text))


@functools.cache
def _parse_once(name: str, text: str) -> Any:
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def random_field_doc(rng: random.Random) -> dict[Any, Any]:
    """A field-shaped document with random parts."""
    doc: dict[Any, Any] = {}
    for key in FIELD_KEYS:
        if rng.random() < 0.7:
            doc[key] = random_value(rng)
    if rng.random() < 0.8:
        doc["lettuce"] = [[random_scalar(rng), random_scalar(rng)]
                          for _ in range(rng.randint(0, 4))]
    if rng.random() < 0.5:
        doc["conditions"] = {rng.choice(CONDITION_KEYS): random_value(rng)
                             for _ in range(rng.randint(0, 5))}
    return doc


def random_set_items(rng: random.Random) -> list[str]:
    """``--set`` items: real or made-up keys with random YAML values (or no '=')."""
    from lettuce_harvester.control.config import GROUPS
    from lettuce_harvester.params import specs

    names = [s.name for prefix, cls in GROUPS.items() for s in specs(cls, prefix)]
    items = []
    for _ in range(rng.randint(1, 3)):
        key = rng.choice(names) if rng.random() < 0.85 else rng.choice(("mpc.x", "", "a.b.c"))
        value = random_value(rng) if rng.random() < 0.6 else rng.choice(NASTY_TOKENS)
        text = value if isinstance(value, str) and rng.random() < 0.5 else \
            yaml.safe_dump(value, default_flow_style=True, width=10**9).strip()
        if text.endswith("\n...") or text.endswith("..."):
            text = text.rsplit("...", 1)[0].strip()
        items.append(f"{key}={text}" if rng.random() < 0.95 else key)
    return items


# ----------------------------------------------------------------------------------- loaders


def _params_loaders(name: str) -> list[Callable[[Path], Any]]:
    """Every loader of a shipped params file (by its name)."""
    from lettuce_harvester.can.config import load_bridge_config, load_ecu_config
    from lettuce_harvester.control.config import load_controller_config
    from lettuce_harvester.nodes.launch_support import EXECUTABLES, node_parameters
    from lettuce_harvester.perception.detector import load_camera_config
    from lettuce_harvester.sim.config import load_sim_config

    table: dict[str, list[Callable[[Path], Any]]] = {
        "mpc.yaml": [load_controller_config],
        "sim_vehicle.yaml": [load_sim_config],
        "can_bridge.yaml": [load_bridge_config, load_ecu_config],
        "camera.yaml": [load_camera_config],
    }
    launch = [lambda p, n=n: node_parameters(n, [p]) for n in EXECUTABLES]
    return table.get(name, []) + launch


def load(kind: str, name: str, content: str | bytes | list[str], workdir: Path) -> bool:
    """Feed one input to its loaders: True if all accepted it, False if one refused it with its
    documented error. Anything else (a crash) propagates."""
    from lettuce_harvester.params import ParamError
    from lettuce_harvester.sim.field import FieldError, load_field

    if kind == "set":
        from lettuce_harvester.control.config import load_controller_config

        try:
            load_controller_config(None, "mpc", list(content))
        except ParamError:
            return False
        return True
    path = workdir / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(str(content), encoding="utf-8", errors="surrogatepass")
    if kind == "field":
        try:
            load_field(path)
        except FieldError:
            return False
        return True
    if kind == "calibration":
        from lettuce_harvester.perception.camera_model import load_calibration

        loaders: list[Callable[[Path], Any]] = [load_calibration]
    else:
        loaders = _params_loaders(name)
    accepted = True
    for loader in loaders:
        try:
            loader(path)
        except ParamError:
            accepted = False
    return accepted
