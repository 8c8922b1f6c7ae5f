"""Differentiable quadratic-programming graph matching (Learnable Graph Matching, He et al. CVPR 2021).

The relaxed matching of n tracks to m detections is the convex QP

    min_x  1/2 x^T Q x + p^T x   s.t.  X 1 <= 1,  X^T 1 <= 1,  X >= 0        (x = vec(X), row-major)

with Q = 2 L^T L + eps I, L x = vec(A_T X - X A_D) (Koopmans-Beckmann edge term) and p = -(alpha S + beta).
A whole batch is solved at once by a Mehrotra primal-dual interior-point method in float64 torch,
exploiting the constraint structure (G^T W G = diag + two Kronecker blocks) so each step is one
batched Cholesky; the result is then polished on its active set (one equality-constrained solve),
which makes it exact to rounding. Gradients come from the KKT conditions on that active set
(implicit differentiation, one more such solve): no external solver and no unrolling.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment


def _apply_g(x: torch.Tensor, n: int, m: int) -> torch.Tensor:
    """G x for G = [row sums; column sums; -I]."""
    grid = x.view(-1, n, m)
    return torch.cat([grid.sum(2), grid.sum(1), -x], 1)


def _apply_gt(z: torch.Tensor, n: int, m: int) -> torch.Tensor:
    """G^T z."""
    zr, zc, zx = z[:, :n], z[:, n:n + m], z[:, n + m:]
    return (zr[:, :, None] + zc[:, None, :]).reshape(-1, n * m) - zx


def _gtwg(w: torch.Tensor, n: int, m: int) -> torch.Tensor:
    """G^T diag(w) G as a dense (B, nm, nm) matrix, built from its Kronecker structure."""
    b = w.shape[0]
    wr, wc, wx = w[:, :n], w[:, n:n + m], w[:, n + m:]
    eye_n = torch.eye(n, dtype=w.dtype, device=w.device)
    eye_m = torch.eye(m, dtype=w.dtype, device=w.device)
    rows = wr[:, :, None, None, None] * eye_n[None, :, None, :, None] * torch.ones_like(eye_m)[None, None, :, None, :]
    cols = wc[:, None, :, None, None] * eye_m[None, None, :, None, :] * torch.ones_like(eye_n)[None, :, None, :, None]
    out = (rows + cols).reshape(b, n * m, n * m)
    return out + torch.diag_embed(wx)


def _h(b: int, n: int, m: int, like: torch.Tensor) -> torch.Tensor:
    return torch.cat([like.new_ones(b, n + m), like.new_zeros(b, n * m)], 1)


def _max_step(v: torch.Tensor, dv: torch.Tensor) -> torch.Tensor:
    """Largest step in [0, 1] keeping v + step * dv >= 0, per batch element."""
    ratio = torch.where(dv < 0, -v / dv.clamp(max=-1e-300), torch.full_like(v, float("inf")))
    return ratio.min(1).values.clamp(max=1.0)


def _direction(chol: torch.Tensor, r_d: torch.Tensor, s: torch.Tensor, z: torch.Tensor, r_c: torch.Tensor,
               n: int, m: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Newton direction (dx, ds, dz) for the dual residual r_d and complementarity target r_c."""
    rhs = -r_d + _apply_gt(r_c / s, n, m)
    dx = torch.cholesky_solve(rhs[:, :, None], chol)[:, :, 0]
    ds = -_apply_g(dx, n, m)
    return dx, ds, (-r_c - z * ds) / s


def solve_qp(q: torch.Tensor, p: torch.Tensor, n: int, m: int, tol: float = 1e-12,
             max_iter: int = 60) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Interior-point solve of the batch (float64 in, float64 out); returns x, the slacks s and duals z."""
    b = q.shape[0]
    h = _h(b, n, m, p)
    x = p.new_full((b, n * m), 0.5 / max(n, m))
    s = h - _apply_g(x, n, m)
    z = torch.ones_like(s)
    k = s.shape[1]
    for _ in range(max_iter):
        r_d = torch.bmm(q, x[:, :, None])[:, :, 0] + p + _apply_gt(z, n, m)
        mu = (s * z).sum(1) / k
        running = (mu >= tol) | (r_d.abs().amax(1) >= tol ** 0.5)
        if not bool(running.any()):
            break
        chol, _ = torch.linalg.cholesky_ex(q + _gtwg(z / s, n, m))
        dx, ds, dz = _direction(chol, r_d, s, z, s * z, n, m)
        step = torch.minimum(_max_step(s, ds), _max_step(z, dz))
        mu_aff = ((s + step[:, None] * ds) * (z + step[:, None] * dz)).sum(1) / k
        sigma = (mu_aff / mu.clamp(min=1e-300)).clamp(0, 1) ** 3
        dx, ds, dz = _direction(chol, r_d, s, z, s * z + ds * dz - (sigma * mu)[:, None], n, m)
        step = (0.99 * torch.minimum(_max_step(s, ds), _max_step(z, dz))).clamp(max=1.0)
        step = torch.where(running & torch.isfinite(dx).all(1), step, torch.zeros_like(step))[:, None]
        dx, ds, dz = (torch.nan_to_num(d) for d in (dx, ds, dz))
        x, s, z = x + step * dx, s + step * ds, z + step * dz
    return x, s, z


def _sum_matrix(n: int, m: int, like: torch.Tensor) -> torch.Tensor:
    """C (n+m, nm): the row-sum and column-sum constraints."""
    eye_n = torch.eye(n, dtype=like.dtype, device=like.device)
    eye_m = torch.eye(m, dtype=like.dtype, device=like.device)
    rows = (eye_n[:, :, None] * like.new_ones(m)[None, None, :]).reshape(n, n * m)
    cols = (like.new_ones(n)[None, :, None] * eye_m[:, None, :]).reshape(m, n * m)
    return torch.cat([rows, cols], 0)


def _active_solve(q: torch.Tensor, r: torch.Tensor, b: torch.Tensor, active: torch.Tensor, fixed: torch.Tensor,
                  n: int, m: int) -> tuple[torch.Tensor, torch.Tensor]:
    """min 1/2 u^T Q u - r^T u  s.t. C_A u = b_A (active sums), u_j = 0 (fixed variables), via a Schur complement.

    Returns u and the multipliers v of the sum constraints (0 where inactive). Dependent active sums
    (a full square matching) make the Schur matrix singular; a tiny ridge picks one valid v.
    """
    free = (~fixed).to(q.dtype)
    qf = q * free[:, :, None] * free[:, None, :] + torch.diag_embed(1 - free)
    rf = r * free
    c = _sum_matrix(n, m, q)[None] * free[:, None, :] * active.to(q.dtype)[:, :, None]
    chol, _ = torch.linalg.cholesky_ex(qf)
    qinv_r = torch.cholesky_solve(rf[:, :, None], chol)
    qinv_ct = torch.cholesky_solve(c.transpose(1, 2), chol)
    a = active.to(q.dtype)
    schur = torch.bmm(c, qinv_ct) + torch.diag_embed(1 - a) + 1e-11 * torch.eye(n + m, dtype=q.dtype, device=q.device)
    v = torch.linalg.solve(schur, (torch.bmm(c, qinv_r)[:, :, 0] - b * a))
    u = (qinv_r[:, :, 0] - torch.bmm(qinv_ct, v[:, :, None])[:, :, 0]) * free
    return u, v


def polish(q: torch.Tensor, p: torch.Tensor, x: torch.Tensor, s: torch.Tensor, z: torch.Tensor, n: int, m: int,
           check: float = 1e-9) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Exact solution on the interior point's active set, kept where it is feasible and its multipliers are
    non-negative (else the interior-point solution stays); returns x, active sums, fixed variables."""
    active_all = z > s
    active, fixed = active_all[:, :n + m], active_all[:, n + m:]
    ones = p.new_ones(p.shape[0], n + m)  # one per sum constraint (n x m can be fewer than n + m)
    xp, v = _active_solve(q, -p, ones, active, fixed, n, m)
    sums = _apply_g(xp, n, m)[:, :n + m]
    bound_mult = torch.bmm(q, xp[:, :, None])[:, :, 0] + p + _apply_gt(torch.cat([v, torch.zeros_like(xp)], 1), n, m)
    ok = ((xp >= -check).all(1) & (sums <= 1 + check).all(1) & (v >= -check).all(1)
          & torch.where(fixed, bound_mult >= -check, torch.ones_like(fixed)).all(1))
    return torch.where(ok[:, None], xp.clamp(min=0.0), x), active, fixed


class _QPMatch(torch.autograd.Function):
    """x*(Q, p) with the implicit-function gradient of the KKT system on the active set."""

    @staticmethod
    def forward(ctx, q: torch.Tensor, p: torch.Tensor, n: int, m: int, tol: float) -> torch.Tensor:
        q64, p64 = q.detach().double(), p.detach().double()
        x, s, z = solve_qp(q64, p64, n, m, tol)
        x, active, fixed = polish(q64, p64, x, s, z, n, m)
        ctx.save_for_backward(q64, x, active, fixed)
        ctx.n, ctx.m = n, m
        return x.to(p.dtype)

    @staticmethod
    def backward(ctx, grad_x: torch.Tensor):
        q, x, active, fixed = ctx.saved_tensors
        u, _ = _active_solve(q, grad_x.double(), torch.zeros_like(active, dtype=q.dtype), active, fixed, ctx.n, ctx.m)
        grad_p = -u
        grad_q = -0.5 * (u[:, :, None] * x[:, None, :] + x[:, :, None] * u[:, None, :])
        return grad_q.to(grad_x.dtype), grad_p.to(grad_x.dtype), None, None, None


def edge_operator(a_t: torch.Tensor, a_d: torch.Tensor) -> torch.Tensor:
    """L with L vec(X) = vec(A_T X - X A_D) (row-major vec), batched: (B,n,n), (B,m,m) -> (B,nm,nm)."""
    b, n, m = a_t.shape[0], a_t.shape[1], a_d.shape[1]
    eye_n = torch.eye(n, dtype=a_t.dtype, device=a_t.device)
    eye_m = torch.eye(m, dtype=a_t.dtype, device=a_t.device)
    left = a_t[:, :, None, :, None] * eye_m[None, None, :, None, :]
    right = eye_n[None, :, None, :, None] * a_d.transpose(1, 2)[:, None, :, None, :]
    return (left - right).reshape(b, n * m, n * m)


def qp_matrices(vertex: torch.Tensor, a_t: torch.Tensor, a_d: torch.Tensor, eps: float,
                valid: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Q and p of the relaxed matching; `vertex` (B,n,m) is the linear reward (alpha S + beta).

    Padded pairs (valid False) get no edges and a large cost so their x is driven to 0.
    """
    b, n, m = vertex.shape
    if valid is not None:
        row_ok = valid.any(2).to(a_t.dtype)
        col_ok = valid.any(1).to(a_d.dtype)
        a_t = a_t * row_ok[:, :, None] * row_ok[:, None, :]
        a_d = a_d * col_ok[:, :, None] * col_ok[:, None, :]
        vertex = torch.where(valid, vertex, torch.full_like(vertex, -100.0))
    lop = edge_operator(a_t, a_d)
    eye = torch.eye(n * m, dtype=vertex.dtype, device=vertex.device)
    q = 2 * torch.bmm(lop.transpose(1, 2), lop) + eps * eye
    return q, -vertex.reshape(b, n * m)


def qp_match(vertex: torch.Tensor, a_t: torch.Tensor, a_d: torch.Tensor, eps: float = 1.0,
             valid: torch.Tensor | None = None, tol: float = 1e-10) -> torch.Tensor:
    """Soft assignment X (B,n,m) in [0,1] of the batched QP, differentiable in all inputs."""
    b, n, m = vertex.shape
    out_dtype = torch.promote_types(vertex.dtype, torch.float32)
    if n == 0 or m == 0:
        return vertex.new_zeros(b, n, m, dtype=out_dtype)
    with torch.autocast(vertex.device.type, enabled=False):  # Q in half precision would blur the edge term
        q, p = qp_matrices(vertex.double(), a_t.double(), a_d.double(), eps, valid)
        x = _QPMatch.apply(q, p, n, m, tol)
    return x.reshape(b, n, m).clamp(0.0, 1.0).to(out_dtype)


def linear_assignment(vertex: np.ndarray, threshold: float = 0.0) -> np.ndarray:
    """Hard 0/1 assignment maximising the total reward, keeping only pairs whose reward exceeds `threshold`."""
    out = np.zeros_like(vertex, dtype=np.float32)
    if vertex.size == 0:
        return out
    rows, cols = linear_sum_assignment(-vertex)
    keep = vertex[rows, cols] > threshold
    out[rows[keep], cols[keep]] = 1.0
    return out
