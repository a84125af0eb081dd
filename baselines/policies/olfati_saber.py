r"""Olfati-Saber's flocking algorithm with obstacle avoidance (Algorithm 3) as a baseline policy.

Reference: R. Olfati-Saber, "Flocking for multi-agent dynamic systems: algorithms and theory",
IEEE Trans. Automatic Control 51(3):401-420, 2006 — the α-lattice flocking protocol with
obstacle avoidance by β-agents and a γ navigational feedback ("Algorithm 3").

Notation (q_i position, p_i velocity of vehicle i; everything in metres and in the policy's
internal time unit, see Δt below)
-----------------------------------------------------------------------------------------------
σ-norm and its gradient, for ε > 0::

    ‖z‖_σ = (sqrt(1 + ε‖z‖²) − 1) / ε,        σ_ε(z) = ∇‖z‖_σ = z / sqrt(1 + ε‖z‖²)

bump function, h ∈ (0, 1)::

    ρ_h(z) = 1                                 for z ∈ [0, h)
           = (1 + cos(π (z − h)/(1 − h))) / 2  for z ∈ [h, 1]
           = 0                                 otherwise

action functions, σ1(z) = z / sqrt(1 + z²) (applied to vectors: z / sqrt(1 + ‖z‖²))::

    φ(z)   = ½ [(a + b) σ1(z + c) + (a − b)],   c = |a − b| / sqrt(4ab)
    φ_α(z) = ρ_{h_α}(z / r_α) φ(z − d_α),       r_α = ‖r‖_σ,  d_α = ‖d‖_σ
    φ_β(z) = ρ_{h_β}(z / d_β) (σ1(z − d_β) − 1), d_β = ‖d'‖_σ

control input of vehicle i (Algorithm 3, c1^α = c2^α = 1)::

    u_i = Σ_{j∈N_i} φ_α(‖q_j − q_i‖_σ) n_ij + Σ_{j∈N_i} a_ij(q) (p_j − p_i)            [α]
        + c1^β Σ_{k∈N_i^β} φ_β(‖q̂_ik − q_i‖_σ) n̂_ik + c2^β Σ_k b_ik(q) (p̂_ik − p_i)   [β]
        − c1^γ σ1(q_i − q_r) − c2^γ (p_i − p_r)                                        [γ]

    n_ij = σ_ε(q_j − q_i),      a_ij = ρ_{h_α}(‖q_j − q_i‖_σ / r_α),
    n̂_ik = σ_ε(q̂_ik − q_i),    b_ik = ρ_{h_β}(‖q̂_ik − q_i‖_σ / d_β),

with N_i = {j ≠ i : ‖q_j − q_i‖ < r} (found with a cKDTree) and N_i^β the β-agents of i: for
every part (polygon) of ``env.obstacles`` and for each of the 4 walls of the map bounds whose
distance to q_i is below r', the boundary point q̂_ik nearest to q_i
(``shapely.shortest_line``, vectorised over all (vehicle, polygon) pairs found by one STRtree
``dwithin`` query).  Its velocity is the projection of p_i on the tangent of the boundary at
q̂_ik, p̂_ik = (I − a aᵀ) p_i with the unit normal a = (q_i − q̂_ik)/‖q_i − q̂_ik‖ (for a wall, a
is the wall's normal; for a polygon the direction to its nearest point is normal to the
boundary there, so this is the paper's hyperplane construction applied to the tangent line).

γ-agent: a static rendezvous point, q_r = ``env.goal``, p_r = 0.

Discretisation (the env is a single integrator)
-----------------------------------------------
The env executes a displacement per step; the policy keeps a velocity p_i per vehicle (zero at
``reset``) and runs the double integrator with semi-implicit Euler::

    p_i ← p_i + u_i Δt,  then |p_i| ≤ u_max / Δt  (speed clip: the step never exceeds u_max),
    action_i = p_i Δt / u_max                    (norm ≤ 1; the env moves q_i by p_i Δt).

Before each update p_i is reset to the *measured* velocity ``env.velocities[i] / Δt`` (the
displacement the env really executed): where the env cut a move at an obstacle or cancelled it
at another vehicle, the vehicle does not keep pushing with a phantom velocity.  Where no move
was cut, this is exactly the internal velocity (``measured_velocity=False`` keeps the purely
internal one).

Length and time units
---------------------
The σ-norm is not scale free (‖z‖_σ ≈ ‖z‖²/2 for ‖z‖ ≪ 1/√ε, ≈ ‖z‖/√ε beyond), so ε = 0.1 and
a = b = 5 only give the paper's force shapes at the paper's scale.  The policy therefore runs
the equations in the paper's length unit ℓ = d / 7 (``length_unit``; the lattice spacing is 7
units as in the paper's simulations): q̃ = q/ℓ, p̃ = p/ℓ, and the obstacle geometry is queried
in metres and converted.  (Run in metres, ``length_unit=1``, at d = 1 m the repulsion at
contact is ≈ 0.6 instead of ≈ 6 per neighbour and the flock is crushed by the γ pull.)  Time:
Δt (``dt``) internal time units per env step.

Parameter values (all overridable by constructor keyword arguments)
-------------------------------------------------------------------
* d = ``env.controller_params.d`` (the benchmark's spacing), r = 1.2 d, d' = 0.6 d,
  r' = 1.2 d' — the ratios of the paper's simulations (d = 7, r = 1.2 d, d' = 0.6 d, r' = 1.2 d');
  in units of ℓ: d = 7, r = 8.4, d' = 4.2, r' = 5.04.
* ε = 0.1, a = b = 5 (so c = 0 and φ is odd), h_α = 0.2, h_β = 0.9 — the paper's values.
* c1^α = c2^α = 1 (the α terms as written above).
* Δt = 0.1.  The α-lattice is a spring of stiffness k ≈ 5 σ'(7)² ≈ 41 per bond
  (σ'(z) = z/sqrt(1+εz²)); the semi-implicit Euler step is stable for ω Δt < 2 with
  ω² ≈ 6k the fastest mode of a hexagonal patch (ω ≈ 16), so Δt = 0.1 (ω Δt ≈ 1.6) is about
  the largest stable step; the largest step is wanted because the γ gain (below) must stay
  small, and then Δt alone sets how fast the flock can accelerate per env step.  Measured
  (seed 0): Δt = 0.05 reaches the goal of paper-fig3 later and with more splits, 0.15
  did not gather on paper-fig3 within 600 steps.
* c1^γ = 3.  The γ pull must stay *below* the α repulsion the lattice can oppose (|φ| ≤ 5,
  ≈ 6 per neighbour at contact): the paper keeps the γ feedback weaker than the α-lattice, and
  with c1^γ = 10 or 30 a flock pressed against an obstacle is crushed into contact (measured
  on paper-fig3, seed 0, 600 steps: 0 / ≈ 4 000 / ≈ 8 000 vehicle collisions for
  c1^γ = 3 / 10 / 30; c1^γ = 2 is slower and splits more).
* c2^γ = c1^γ Δt / (0.8 u_max/ℓ) (``cruise = 0.8``): far from the goal σ1 saturates and the
  terminal speed c1^γ / c2^γ is 0.8 u_max per env step, leaving 20 % headroom for the α
  corrections below the speed clip (c2^γ = 0.18 at u_max = 0.3 m, d = 1 m; 0.21 at
  u_max = 0.5 m, d = 2 m).  This is far from critical damping (c2 = 2√c1 would cap the speed
  at √c1/2 = 0.87 units per time unit, about 0.012 m per step at d = 1 m): near the goal the γ
  loop is underdamped, and the consensus term damps the flock's internal motion.
* c1^β = 10 c1^γ = 30 and c2^β = 0.8 / Δt = 8 (β dominates α and γ near an obstacle, the
  paper's ordering): |φ_β| ≥ 1 well inside d', so the repulsion exceeds the γ pull by a
  factor of ≈ 10 ‖n̂‖ / 1 there; c2^β Δt = 0.8 removes most of the velocity normal to the
  boundary in one step.

Known limitation (kept on purpose)
----------------------------------
The γ-agent pulls every vehicle straight towards the goal.  Behind a concave obstacle (the
``u-trap`` scenario: a cup facing the start with the goal behind its bottom) the straight pull
and the β repulsion balance inside the cup and the flock gets stuck in the local minimum —
exactly the failure a navigation function is meant to remove, and the comparison the benchmark
wants.  The default policy therefore does *not* use the env's navigation function.

Option ``nav_gamma=True`` (a deviation from the paper, off by default) replaces the straight
pull by the navigation function's descent: −c1^γ σ1(f(q_i) ∇f(q_i)/‖∇f(q_i)‖), i.e. the same
saturated shape with the goal offset q_i − q_r replaced by the free-path distance f along
∇f (in open space the two coincide up to the grid's metric).  Where f or ∇f is not finite the
straight pull is used.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy.spatial import cKDTree

from voroflock_env.actions import clip_to_unit_disc

from .base import Policy

PAPER_D = 7.0  # the lattice spacing of the paper's simulations, in its length unit

__all__ = [
    "OlfatiSaberPolicy",
    "sigma_norm",
    "sigma_grad",
    "sigma_1",
    "bump",
    "phi",
    "phi_alpha",
    "phi_beta",
]


# ------------------------------------------------------------------------- the paper's functions
def sigma_norm(z, eps: float = 0.1):
    """‖z‖_σ of the vectors along the last axis of ``z``."""
    z = np.asarray(z, float)
    return (np.sqrt(1.0 + eps * np.einsum("...i,...i->...", z, z)) - 1.0) / eps


def sigma_norm_scalar(x, eps: float = 0.1):
    """‖x‖_σ of a (non-negative) scalar distance x."""
    x = np.asarray(x, float)
    return (np.sqrt(1.0 + eps * x * x) - 1.0) / eps


def sigma_grad(z, eps: float = 0.1):
    """σ_ε(z) = z / sqrt(1 + ε‖z‖²), along the last axis."""
    z = np.asarray(z, float)
    return z / np.sqrt(1.0 + eps * np.einsum("...i,...i->...", z, z))[..., None]


def sigma_1(z):
    """σ1(z) = z / sqrt(1 + z²) for scalars (elementwise)."""
    z = np.asarray(z, float)
    return z / np.sqrt(1.0 + z * z)


def sigma_1_vec(z):
    """σ1 of vectors along the last axis: z / sqrt(1 + ‖z‖²)."""
    z = np.asarray(z, float)
    return z / np.sqrt(1.0 + np.einsum("...i,...i->...", z, z))[..., None]


def bump(z, h: float):
    """ρ_h(z): 1 on [0, h), a cosine fall to 0 on [h, 1], 0 beyond (and below 0)."""
    z = np.asarray(z, float)
    out = np.where((z >= 0) & (z < h), 1.0, 0.0)
    mid = (z >= h) & (z <= 1.0)
    return np.where(mid, 0.5 * (1.0 + np.cos(np.pi * (z - h) / (1.0 - h))), out)


def phi(z, a: float = 5.0, b: float = 5.0):
    """φ(z) = ½[(a+b) σ1(z+c) + (a−b)], c = |a−b|/sqrt(4ab)."""
    c = abs(a - b) / math.sqrt(4.0 * a * b)
    return 0.5 * ((a + b) * sigma_1(np.asarray(z, float) + c) + (a - b))


def phi_alpha(z, r_alpha: float, d_alpha: float, h: float = 0.2, a: float = 5.0, b: float = 5.0):
    """φ_α(z) = ρ_h(z/r_α) φ(z − d_α), z a σ-norm."""
    z = np.asarray(z, float)
    return bump(z / r_alpha, h) * phi(z - d_alpha, a, b)


def phi_beta(z, d_beta: float, h: float = 0.9):
    """φ_β(z) = ρ_h(z/d_β)(σ1(z − d_β) − 1), z a σ-norm (always ≤ 0: repulsive)."""
    z = np.asarray(z, float)
    return bump(z / d_beta, h) * (sigma_1(z - d_beta) - 1.0)


# ------------------------------------------------------------------------- the policy
class OlfatiSaberPolicy(Policy):
    """Olfati-Saber's Algorithm 3 (α-lattice + β obstacle agents + γ goal feedback).

    See the module docstring for the equations, the discretisation and every parameter.
    Keyword arguments override the defaults; ``None`` means "derive from the env":

    * geometry: ``d`` (m; None: ``env.controller_params.d``), ``r_ratio`` (r/d),
      ``d_beta_ratio`` (d'/d), ``r_beta_ratio`` (r'/d'), ``length_unit`` (ℓ in m; None: d/7);
    * shapes: ``eps``, ``a``, ``b``, ``h_alpha``, ``h_beta``;
    * gains: ``c1_alpha``, ``c2_alpha``, ``c1_beta`` (None: ``beta_ratio`` · c1^γ),
      ``c2_beta`` (None: ``beta_relax`` / Δt), ``c1_gamma``, ``c2_gamma`` (None: terminal
      speed ``cruise`` · u_max per step);
    * ``dt`` (internal time per env step), ``nav_gamma`` (γ along −∇f; a deviation, off),
      ``measured_velocity`` (resync p with the executed displacement), ``walls`` (the map
      bounds as β-agents).
    """

    name = "olfati-saber"

    def __init__(
        self,
        *,
        d: float | None = None,
        r_ratio: float = 1.2,
        d_beta_ratio: float = 0.6,
        r_beta_ratio: float = 1.2,
        eps: float = 0.1,
        a: float = 5.0,
        b: float = 5.0,
        h_alpha: float = 0.2,
        h_beta: float = 0.9,
        dt: float = 0.1,
        c1_alpha: float = 1.0,
        c2_alpha: float = 1.0,
        c1_beta: float | None = None,
        c2_beta: float | None = None,
        c1_gamma: float = 3.0,
        c2_gamma: float | None = None,
        nav_gamma: bool = False,
        measured_velocity: bool = True,
        walls: bool = True,
        length_unit: float | None = None,
        cruise: float = 0.8,
        beta_ratio: float = 10.0,
        beta_relax: float = 0.8,
    ) -> None:
        if dt <= 0:
            raise ValueError(f"dt: expected > 0, got {dt}")
        self.d_override = d
        self.r_ratio = float(r_ratio)
        self.d_beta_ratio = float(d_beta_ratio)
        self.r_beta_ratio = float(r_beta_ratio)
        self.eps = float(eps)
        self.a = float(a)
        self.b = float(b)
        self.h_alpha = float(h_alpha)
        self.h_beta = float(h_beta)
        self.dt = float(dt)
        self.c1_alpha = float(c1_alpha)
        self.c2_alpha = float(c2_alpha)
        self._gains = {"c1_beta": c1_beta, "c2_beta": c2_beta, "c1_gamma": c1_gamma, "c2_gamma": c2_gamma}
        self.nav_gamma = bool(nav_gamma)
        self.measured_velocity = bool(measured_velocity)
        self.walls = bool(walls)
        self.length_unit = length_unit
        self.cruise = float(cruise)
        self.beta_ratio = float(beta_ratio)
        self.beta_relax = float(beta_relax)
        self.p = None
        self.last_u = None

    # ------------------------------------------------------------------ episode
    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        env = self.env
        params = env.controller_params
        d_m = float(self.d_override if self.d_override is not None else params.d)
        # work in the paper's length unit: ℓ = d / 7 m makes the lattice spacing 7 units
        self.ell = float(self.length_unit) if self.length_unit is not None else d_m / PAPER_D
        self.u_max = float(params.u_max) / self.ell  # top step, in units of ℓ
        self.d = d_m / self.ell
        self.r = self.r_ratio * self.d
        self.d_prime = self.d_beta_ratio * self.d
        self.r_prime = self.r_beta_ratio * self.d_prime
        self.r_alpha = float(sigma_norm_scalar(self.r, self.eps))
        self.d_alpha = float(sigma_norm_scalar(self.d, self.eps))
        self.d_beta = float(sigma_norm_scalar(self.d_prime, self.eps))
        g = self._gains
        self.c1_gamma = float(g["c1_gamma"])
        if g["c2_gamma"] is not None:
            self.c2_gamma = float(g["c2_gamma"])
        else:  # terminal speed c1/c2 (σ1 saturated) = cruise * u_max per env step
            self.c2_gamma = self.c1_gamma * self.dt / (self.cruise * self.u_max)
        self.c1_beta = float(g["c1_beta"]) if g["c1_beta"] is not None else self.beta_ratio * self.c1_gamma
        self.c2_beta = float(g["c2_beta"]) if g["c2_beta"] is not None else self.beta_relax / self.dt
        n = len(env.possible_agents)
        self.p = np.zeros((n, 2))
        self._index = {agent: i for i, agent in enumerate(env.possible_agents)}
        self.goal = np.asarray(env.goal, float) / self.ell
        # obstacle parts (polygons) for the β-agents, with a spatial index
        obstacles = env.obstacles
        parts = [] if obstacles is None or obstacles.is_empty else list(shapely.get_parts(obstacles))
        self._parts = np.asarray(parts, dtype=object)
        self._tree = shapely.STRtree(self._parts) if len(parts) else None
        self._bounds = tuple(float(v) / self.ell for v in env.scenario.map.bounds)

    # ------------------------------------------------------------------ control
    def predict(self, observations: dict) -> dict:
        env = self.env
        if self.p is None:
            raise RuntimeError("call reset(env, seed) before predict()")
        q = env.positions / self.ell
        if self.measured_velocity and env.step_count > 0:
            self.p = env.velocities / (self.ell * self.dt)
        p = self.p
        u = self.alpha_term(q, p) + self.beta_term(q, p) + self.gamma_term(q, p)
        u = np.where(np.isfinite(u), u, 0.0)
        p = p + u * self.dt
        vmax = self.u_max / self.dt
        speed = np.linalg.norm(p, axis=1, keepdims=True)
        p = np.where(speed > vmax, p * (vmax / np.maximum(speed, 1e-300)), p)
        self.p = p
        self.last_u = u
        actions = p * (self.dt / self.u_max)
        actions = clip_to_unit_disc(actions)
        return {agent: actions[self._index[agent]].copy() for agent in observations}

    def alpha_term(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Σ φ_α(‖q_j−q_i‖_σ) n_ij + Σ a_ij (p_j − p_i) over neighbours within r."""
        n = len(q)
        u = np.zeros((n, 2))
        if n < 2:
            return u
        pairs = cKDTree(q).query_pairs(self.r, output_type="ndarray")
        if not len(pairs):
            return u
        i, j = pairs[:, 0], pairs[:, 1]
        z = q[j] - q[i]
        dist = np.linalg.norm(z, axis=1)
        keep = dist < self.r
        i, j, z = i[keep], j[keep], z[keep]
        zs = sigma_norm(z, self.eps)
        grad = phi_alpha(zs, self.r_alpha, self.d_alpha, self.h_alpha, self.a, self.b)[:, None] * sigma_grad(z, self.eps)
        cons = bump(zs / self.r_alpha, self.h_alpha)[:, None] * (p[j] - p[i])
        f_ij = self.c1_alpha * grad + self.c2_alpha * cons  # force on i from j; on j it is −f_ij
        np.add.at(u, i, f_ij)
        np.add.at(u, j, -f_ij)
        return u

    def beta_agents(self, q: np.ndarray):
        """(vehicle index, q̂, unit normal a pointing from the boundary to the vehicle) of every
        β-agent within r' (obstacle parts and, if ``walls``, the 4 walls)."""
        idx, qhat = [], []
        if self._tree is not None:
            pts = shapely.points(q * self.ell)  # the obstacles are in metres
            vi, pj = self._tree.query(pts, predicate="dwithin", distance=self.r_prime * self.ell)
            if len(vi):
                lines = shapely.shortest_line(self._parts[pj], pts[vi])
                coords = shapely.get_coordinates(lines).reshape(-1, 2, 2)
                idx.append(vi)
                qhat.append(coords[:, 0] / self.ell)
        if self.walls:
            xmin, ymin, xmax, ymax = self._bounds
            x, y = q[:, 0], q[:, 1]
            cand = (
                (x - xmin, np.stack([np.full_like(x, xmin), y], 1)),
                (xmax - x, np.stack([np.full_like(x, xmax), y], 1)),
                (y - ymin, np.stack([x, np.full_like(y, ymin)], 1)),
                (ymax - y, np.stack([x, np.full_like(y, ymax)], 1)),
            )
            for dist, point in cand:
                sel = np.flatnonzero((dist < self.r_prime) & (dist > 0))
                idx.append(sel)
                qhat.append(point[sel])
        if not idx:
            return np.zeros(0, dtype=np.intp), np.zeros((0, 2)), np.zeros((0, 2))
        idx = np.concatenate(idx).astype(np.intp)
        qhat = np.concatenate(qhat).reshape(-1, 2)
        off = q[idx] - qhat
        dist = np.linalg.norm(off, axis=1)
        ok = (dist > 1e-12) & (dist < self.r_prime)  # a vehicle on/inside a boundary has no normal
        idx, qhat, off, dist = idx[ok], qhat[ok], off[ok], dist[ok]
        return idx, qhat, off / dist[:, None]

    def beta_term(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """c1^β Σ φ_β(‖q̂−q_i‖_σ) n̂_ik + c2^β Σ b_ik (p̂_ik − p_i)."""
        u = np.zeros((len(q), 2))
        idx, qhat, normal = self.beta_agents(q)
        if not len(idx):
            return u
        z = qhat - q[idx]
        zs = sigma_norm(z, self.eps)
        grad = phi_beta(zs, self.d_beta, self.h_beta)[:, None] * sigma_grad(z, self.eps)
        pi = p[idx]
        phat = pi - np.einsum("ij,ij->i", pi, normal)[:, None] * normal  # (I − a aᵀ) p_i
        cons = bump(zs / self.d_beta, self.h_beta)[:, None] * (phat - pi)
        np.add.at(u, idx, self.c1_beta * grad + self.c2_beta * cons)
        return u

    def gamma_term(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """−c1^γ σ1(q_i − q_r) − c2^γ (p_i − p_r), p_r = 0 (or the navigation-function pull)."""
        offset = q - self.goal
        if self.nav_gamma:
            f, g = self.env.navigation_function.value_and_gradient(q * self.ell)
            f = f / self.ell  # f is in metres, ∇f dimensionless
            gn = np.linalg.norm(g, axis=1)
            ok = np.isfinite(f) & np.all(np.isfinite(g), axis=1) & (gn > 0)
            nav_offset = np.where(ok[:, None], g * (np.where(ok, f, 0.0) / np.where(ok, gn, 1.0))[:, None], 0.0)
            offset = np.where(ok[:, None], nav_offset, offset)
        return -self.c1_gamma * sigma_1_vec(offset) - self.c2_gamma * p
