"""The private attributes of other packages that simcrowd relies on, each checked for what it is
relied on for, so an upgrade that removes one or changes its meaning fails here, by name, rather
than slowing the MPC or serving stale weights without a word."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch

from simcrowd.simulation.planners.mpc import qp as mpc


def _qp() -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
    """A small QP with active bounds: min x^T P x / 2 + q^T x, l <= A x <= u."""
    rng = np.random.default_rng(0)
    m = rng.normal(size=(6, 6))
    P = sp.csc_matrix(np.triu(m @ m.T + np.eye(6)))
    A = sp.csc_matrix(np.vstack([np.eye(6), rng.normal(size=(3, 6))]))
    return P, rng.normal(size=6), A, -0.2 * np.ones(9), 0.2 * np.ones(9)


def test_osqp_private_solver_is_there_and_solves_as_the_wrapper() -> None:
    """``OSQP._solver``, osqp's compiled solver, which the MPC calls directly to skip the
    wrapper's per-solve copies: present with the methods ``mpc._Solver`` calls, and giving the
    wrapper's floats, first solve and after an update of the values."""
    P, q, A, lo, hi = _qp()
    direct = mpc._Solver(P, q, A, lo, hi, dict(eps_abs=1e-8, eps_rel=1e-8))
    assert direct.ext is not None, (
        "osqp.OSQP()._solver is gone or lacks update_data_vec / update_data_mat / warm_start / "
        "solve / info / solution: simcrowd.simulation.planners.mpc.qp._Solver falls back to osqp's "
        "slower public wrapper; port _Solver to this osqp's compiled solver or drop the direct path"
    )
    wrapper = mpc._Solver(P, q, A, lo, hi, dict(eps_abs=1e-8, eps_rel=1e-8))
    wrapper.ext = None  # the public path
    x0, y0 = np.zeros(6), np.zeros(9)
    for step in range(2):
        if step:
            q2, ax = q[::-1].copy(), A.data * 1.1
            for s in (direct, wrapper):
                s.update(q2, lo * 2, hi * 2, ax, np.arange(len(ax)))
        got, want = direct.solve(x0, y0), wrapper.solve(x0, y0)
        assert got[0] == want[0] and got[4] == want[4], "osqp's OSQP._solver: status or iterations differ"
        np.testing.assert_array_equal(got[1], want[1], err_msg="osqp's OSQP._solver: x differs")
        np.testing.assert_array_equal(got[2], want[2], err_msg="osqp's OSQP._solver: y differs")


def test_torch_version_counter_moves_with_every_in_place_change() -> None:
    """``Tensor._version``, torch's in-place change counter, on which Social-PEC's PEC keys the
    distance weights it keeps between forecasts: it must move on an optimiser step, a loaded state
    and any in-place write, and stay put when the tensor is only read."""
    p = torch.nn.Parameter(torch.randn(4, 2))
    assert isinstance(getattr(p, "_version", None), int), "torch's Tensor._version is gone"
    seen = [p._version]

    def moved(what: str) -> None:
        assert p._version > seen[-1], f"torch's Tensor._version did not move on {what}"
        seen.append(p._version)

    opt = torch.optim.SGD([p], lr=0.1)
    p.square().sum().backward()
    assert p._version == seen[-1], "torch's Tensor._version moved on a read"
    opt.step()
    moved("an optimiser step")
    module = torch.nn.Linear(2, 1)
    w = module.weight
    before = w._version
    module.load_state_dict({"weight": torch.ones(1, 2), "bias": torch.zeros(1)})
    assert w._version > before, "torch's Tensor._version did not move on load_state_dict"
    with torch.no_grad():
        p.mul_(2.0)
    moved("an in-place write")
