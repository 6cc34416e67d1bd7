"""OSQP and Clarabel (through Drake's MathematicalProgram) in the closed loop: the same
problem as DAQP (one formulation, ``core.wrench_qp``), no failed solve, the same outcome.

Thresholds: the issue's acceptance (CoM within 1 mm of DAQP's run, commanded forces
within 5 N): the back ends' tolerances (OSQP eps 1e-5, Clarabel 1e-8) leave < 0.1 N in
the forces on recorded QPs (``toro-balance bench``), which the closed loop must not
amplify.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from conftest import run_scenario

from toro_balance.analysis import com_trajectory

PUSH = "disturbances.pushes=[{body: pelvis, start_time: 1.0, duration: 0.05, force_W: [0, 400, 0]}]"
CASES = {"stand_push": ("stand", [PUSH], 3.0), "box_lift": ("box_lift", [], None)}


@functools.cache
def _run(case: str, backend: str):
    name, overrides, duration = CASES[case]
    result, s = run_scenario(
        name, *overrides, f"controller.balancer.qp_solver={backend}", duration=duration
    )
    t, com, _ = com_trajectory(result)
    _, W = result.logs["wrench_command"]
    return s, t, com, np.array(W)


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("backend", ["osqp", "clarabel"])
def test_iterative_back_ends_match_daqp_in_closed_loop(case, backend):
    s_ref, t_ref, com_ref, W_ref = _run(case, "daqp")
    s, t, com, W = _run(case, backend)
    assert not s["fell"] and not s_ref["fell"]
    assert s["qp_failures"] == 0
    n = min(len(t), len(t_ref))
    assert np.abs(com[:n] - com_ref[:n]).max() < 1e-3
    forces = np.r_[0:3, 6:9, 12:15, 18:21]  # f of each end effector (local frames)
    assert np.abs(W[:n, forces] - W_ref[:n, forces]).max() < 5.0
