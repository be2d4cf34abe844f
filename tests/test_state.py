"""RobotState against Pinocchio's own calls, bit for bit, and its input checks."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_states, robot

from ftc_opt.errors import NonFiniteError, ShapeError
from ftc_opt.model.state import RobotState

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def pinocchio_terms(name: str, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
    """Every term from a fresh Data, each by the Pinocchio call that defines it."""
    r = robot(name)
    m = r.model
    d = m.createData()
    M = pin.crba(m, d, q).copy()
    A = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(m, d, q, qd).copy()
    g = pin.computeGeneralizedGravity(m, d, q).copy()
    pin.forwardKinematics(m, d, q, qd, np.zeros(r.nq))
    x = pin.updateFramePlacement(m, d, r.ee_frame_id).translation.copy()
    Jdqd = pin.getFrameClassicalAcceleration(m, d, r.ee_frame_id, LWA).linear.copy()
    pin.computeJointJacobians(m, d, q)
    J = pin.getFrameJacobian(m, d, r.ee_frame_id, LWA)[:3].copy()
    return {"A": A, "h": h, "g": g, "b": h - g, "x": x, "Jdqd": Jdqd, "J": J, "xd": J @ qd}


@pytest.mark.parametrize("name", ["panda", "humanoid_arm"])
def test_state_terms_are_pinocchio_terms_bit_for_bit(name: str) -> None:
    st = RobotState(robot(name))
    for i, (q, qd, _) in enumerate(random_states(name, 40, seed=5)):
        # plain arrays, lists and strided views take the same path to the same terms
        q_in = q.tolist() if i % 3 == 1 else np.repeat(q, 2)[::2] if i % 3 == 2 else q
        st.update(q_in, qd)
        if i % 2:  # the lazy terms do not depend on what was read before them
            st.A_inv  # noqa: B018
        ref = pinocchio_terms(name, q, qd)
        for key, want in ref.items():
            got = getattr(st, key)
            assert got.shape == want.shape and got.tobytes() == want.tobytes(), (name, i, key)
        np.testing.assert_allclose(st.A_inv @ st.A, np.eye(st.k), atol=1e-9)
        r = st.robot  # and the Jacobian by Pinocchio's other route, to rounding
        J = pin.computeFrameJacobian(r.model, r.model.createData(), q, r.ee_frame_id, LWA)
        np.testing.assert_allclose(st.J, J[:3], rtol=0, atol=1e-12)


def test_rejected_update_names_the_value_and_keeps_the_state() -> None:
    r = robot("panda")
    st = RobotState(r)
    q0, qd0 = r.home.copy(), np.full(r.nq, 0.1)
    st.update(q0, qd0)
    before = {key: getattr(st, key).copy() for key in ("q", "qd", "A", "h", "g", "J", "x")}
    tick = st.tick
    bad_inputs = [
        (np.full(r.nq, np.nan), qd0, NonFiniteError, "q contains"),
        (q0, np.r_[np.inf, np.zeros(r.nq - 1)], NonFiniteError, "qd contains"),
        (np.r_[q0[:-1], -np.inf], qd0, NonFiniteError, "q contains"),
        (q0[:-1], qd0, ShapeError, "q must have shape (7,)"),
        (q0, np.zeros((r.nq, 1)), ShapeError, "qd must have shape (7,)"),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no floating-point warning on the way to the error
        for q, qd, error, words in bad_inputs:
            with pytest.raises(error, match=words.replace("(", r"\(").replace(")", r"\)")):
                st.update(q, qd)
        st.update(np.full(r.nq, 1e200), qd0)  # finite, however large: accepted
        assert st.tick == tick + 1
    st.update(q0, qd0)
    for key, want in before.items():
        assert getattr(st, key).tobytes() == want.tobytes(), key
