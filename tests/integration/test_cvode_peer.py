"""The CVODE peer of benchmarks/sim_speed.py integrates the same closed loop as the reference model.

``sim_speed.py --sections cvode`` times SUNDIALS CVODE (scikit-sundae) against env.step at equal
accuracy on J; that comparison means something only if the peer's numba right-hand side is
TwoLinkISS-v0's closed loop. Checked against ``iac_gym.paper_model`` (the plain-numpy model the
env is tested against): the field at random states, and J at one estimate against Radau at
rtol 1e-10. Skipped where scikit-sundae is not installed (it is in the bench extra).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from iac_gym.paper_model import closed_loop, radau_cost

pytest.importorskip("sksundae")

ESTIMATE = (0.0, 0.0)  # the env's theta = 0: E_hat = 0, J about 1.25
J_RTOL = 2e-8  # CVODE at rtol 1e-10, atol 1e-12 (2.4e-9 off) against Radau at rtol 1e-10, atol 1e-12


@pytest.fixture
def sim_speed(monkeypatch):
    """benchmarks/sim_speed.py as a module (it imports its sibling ``common`` by name)."""
    import importlib

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2] / "benchmarks"))
    return importlib.import_module("sim_speed")


def test_peer_field_is_the_reference_closed_loop(sim_speed):
    rng = np.random.default_rng(0)
    for theta_hat in (ESTIMATE, (1.0, -1.0), (0.3, 0.6)):
        f = closed_loop(theta_hat)
        p = sim_speed.cvode_params(theta_hat)
        for _ in range(20):
            t, y = rng.uniform(0, 2), rng.uniform(-2, 2, 5)
            out = np.empty(5)
            sim_speed.cvode_rhs(t, y, out, p)
            np.testing.assert_allclose(out, f(t, y), rtol=1e-11, atol=1e-9)


def test_peer_jacobian_matches_central_differences_of_the_reference(sim_speed):
    f = closed_loop(ESTIMATE)
    p = sim_speed.cvode_params(ESTIMATE)
    t, y = 0.7, np.array([0.3, -0.2, 0.5, 1.1, 0.4])
    JJ = np.empty((5, 5))
    sim_speed.cvode_jac(t, y, f(t, y), JJ, p)
    h = 1e-6
    ref = np.column_stack([(f(t, y + h * e) - f(t, y - h * e)) / (2 * h) for e in np.eye(5)])
    np.testing.assert_allclose(JJ, ref, rtol=1e-5, atol=1e-4 * np.abs(ref).max())


@pytest.mark.slow
def test_peer_cost_agrees_with_radau(sim_speed):
    J_ref = radau_cost(ESTIMATE)
    peer = sim_speed.CvodePeer(1e-10, 1e-12)
    J = peer.cost(ESTIMATE)
    assert J == pytest.approx(J_ref, rel=J_RTOL)
    # The tolerance tells closed loops apart: a slightly different estimate moves J far beyond it.
    assert abs(peer.cost((0.01, 0.0)) - J_ref) > 100 * J_RTOL * J_ref
