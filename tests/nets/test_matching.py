"""The graph-matching layer against a reference QP solver (cvxpy), its gradients, padding and the fallback."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import torch

from model.nets.matching import linear_assignment, qp_match, qp_matrices


def _instance(seed: int, n: int, m: int, batch: int = 1) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    vertex = 3 * torch.randn(batch, n, m, generator=g, dtype=torch.float64)
    a_t = torch.rand(batch, n, n, generator=g, dtype=torch.float64)
    a_d = torch.rand(batch, m, m, generator=g, dtype=torch.float64)
    return vertex, (a_t + a_t.transpose(1, 2)) / 2, (a_d + a_d.transpose(1, 2)) / 2


def _reference(q: np.ndarray, p: np.ndarray, n: int, m: int) -> np.ndarray:
    x = cp.Variable(n * m)
    grid = cp.reshape(x, (n, m), order="C")
    problem = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(q)) + p @ x),
                         [cp.sum(grid, axis=1) <= 1, cp.sum(grid, axis=0) <= 1, x >= 0])
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    return np.asarray(x.value).reshape(n, m)


@pytest.mark.parametrize("seed,n,m,eps", [(0, 2, 3, 1.0), (1, 3, 3, 0.5), (2, 4, 2, 1.0), (3, 5, 4, 0.2), (4, 1, 2, 1.0),
                                         (5, 3, 1, 0.5)])
def test_agrees_with_cvxpy(seed: int, n: int, m: int, eps: float) -> None:
    vertex, a_t, a_d = _instance(seed, n, m, batch=2)
    x = qp_match(vertex, a_t, a_d, eps)
    q, p = qp_matrices(vertex, a_t, a_d, eps)
    for b in range(2):
        ref = _reference(q[b].numpy(), p[b].numpy(), n, m)
        np.testing.assert_allclose(x[b].numpy(), ref, atol=1e-6)
    assert (x.sum(2) <= 1 + 1e-6).all() and (x.sum(1) <= 1 + 1e-6).all()


def test_gradients_match_finite_differences() -> None:
    vertex, a_t, a_d = _instance(7, 3, 4)
    inputs = tuple(t.clone().requires_grad_() for t in (vertex, a_t, a_d))
    assert torch.autograd.gradcheck(lambda v, t, d: qp_match(v, t, d, 1.0, tol=1e-10), inputs, eps=1e-6, atol=1e-5)


def test_padding_leaves_real_pairs_unchanged() -> None:
    vertex, a_t, a_d = _instance(4, 3, 2)
    alone = qp_match(vertex, a_t, a_d)
    big_v, big_t, big_d = _instance(5, 5, 4)
    big_v[:, :3, :2], big_t[:, :3, :3], big_d[:, :2, :2] = vertex, a_t, a_d
    valid = torch.zeros(1, 5, 4, dtype=torch.bool)
    valid[:, :3, :2] = True
    padded = qp_match(big_v, big_t, big_d, valid=valid)
    np.testing.assert_allclose(padded[:, :3, :2].numpy(), alone.numpy(), atol=1e-6)
    assert float(padded[~valid].abs().max()) < 1e-6


def test_linear_assignment_fallback() -> None:
    vertex = np.array([[0.9, 0.1, -1.0], [0.8, 0.7, 0.0]])
    np.testing.assert_array_equal(linear_assignment(vertex), [[1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(linear_assignment(vertex, threshold=0.75), [[1, 0, 0], [0, 0, 0]])


def test_empty_instances() -> None:
    assert qp_match(torch.zeros(2, 0, 3), torch.zeros(2, 0, 0), torch.zeros(2, 3, 3)).shape == (2, 0, 3)
