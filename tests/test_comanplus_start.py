"""comanplus_arm's table1 start posture: the paper's Table I torques, and the file it came from."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ftc_opt.app.experiments import TABLE1_START
from ftc_opt.model.robot import load_robot

RESULT = Path(__file__).parents[1] / "results" / "comanplus_start.json"


def test_table1_start_has_the_papers_initial_torques() -> None:
    r = load_robot("comanplus_arm")
    q = np.array(TABLE1_START["comanplus_arm"])
    g = pin.computeGeneralizedGravity(r.model, r.model.createData(), q)
    assert g[3] == pytest.approx(4.98, abs=0.005) and g[5] == pytest.approx(-1.91, abs=0.005)
    assert np.all((q > r.q_min + 0.19) & (q < r.q_max - 0.19))


@pytest.mark.skipif(not RESULT.exists(), reason="results/comanplus_start.json not present")
def test_table1_start_is_the_posture_of_the_result_file() -> None:
    data = json.loads(RESULT.read_text(encoding="utf-8"))
    assert tuple(data["solutions"]["torques"]["q"]) == TABLE1_START["comanplus_arm"]
