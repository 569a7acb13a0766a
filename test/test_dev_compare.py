"""``benchmarks/dev_compare.py``: two detector settings compared per condition of the
development worlds, losses flagged, rendered frames cached losslessly, bad settings refused."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.dev_compare import Counts, flags, main


def test_flags_name_lost_heads_and_added_false_detections() -> None:
    """A condition is flagged when the candidate matches at least ``loss`` fewer heads or has
    at least ``false`` more false detections; gains and small changes are not flagged."""
    base = Counts(required=20, detected=18, matched=16)  # 2 false
    assert flags(base, Counts(20, 18, 14), 2, 3) == ["loses 2 heads"]
    assert flags(base, Counts(20, 22, 17), 2, 3) == ["+3 false"]
    assert flags(base, Counts(20, 21, 15), 2, 3) == ["+4 false"]  # -1 head is not flagged
    assert flags(base, Counts(20, 19, 15), 2, 3) == []  # -1 head, +2 false
    assert flags(base, Counts(20, 25, 15), 2, 3) == ["+8 false"]
    assert flags(base, Counts(20, 19, 19), 2, 3) == []
    assert Counts(20, 18, 16).false == 2 and Counts().recall() == 1.0


def test_compares_and_caches_frames(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """On one devset frame: the report has the condition's row and the totals, exits 0, and
    the frame is cached; a second run from the cache prints the same table."""
    args = ["--worlds", "devset", "--conditions", "nominal", "--frames", "1", "--jobs", "1",
            "--set", "min_confidence=0.9", "--cache", str(tmp_path)]
    assert main(args) == 0
    first = capsys.readouterr().out
    assert (tmp_path / "devset" / "nominal_0.pkl").exists()
    assert "devset   nominal" in first and "devset   total" in first
    assert main(args) == 0
    assert capsys.readouterr().out == first


@pytest.mark.parametrize("args", [["--set", "blanched_ratio_min=5"], ["--set", "bogus=1"],
                                  ["--base", "min_confidence"], ["--worlds", "nope"],
                                  ["--worlds", "devset", "--conditions", "no_such"]])
def test_bad_settings_or_selection_exit_2(args: list[str],
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """An out-of-range or unknown parameter, a malformed override, an unknown world or a
    selection without frames is refused with exit 2 and a reason, before anything renders."""
    assert main(args) == 2
    assert "dev_compare:" in capsys.readouterr().err
