"""Car-like vehicles simulated with pymunk (the paper's Section V.B).

Every car is a rigid box (``length`` × ``width``, ``mass``, moment of a uniform box) on a
frictionless plane; all the "ground friction" comes from the tyre forces below.  Obstacles
are *ditches* (the paper's Fig. 6): touching one crashes the car for good.

World
-----
* One fresh :class:`pymunk.Space` per :class:`CarWorld` (Chipmunk caches contact impulses
  between steps, so a run can only be reproduced from a new space).  Gravity 0, damping 1
  (none), ``collision_slop`` from :func:`collision_slop`.
* Cars: dynamic bodies with a ``Poly.create_box`` shape, collision type :data:`CAR`, friction
  :data:`CAR_FRICTION`, elasticity 0.
* Obstacles: static :class:`pymunk.Segment` s (radius :data:`SEGMENT_RADIUS`) along *every ring*
  (exterior and holes) of every obstacle polygon, collision type :data:`OBSTACLE`, so a
  non-convex outline stays non-convex (``pymunk.Poly`` would take the convex hull).  The map
  bounds ``(xmin, ymin, xmax, ymax)`` are 4 segments of collision type :data:`WALL`.  All are
  attached to ``space.static_body``.
* ``begin`` handlers (``space.on_collision``): car–obstacle and car–wall mark the car
  *crashed*; car–car counts one contact per begin event (per pair, per time it starts touching).
* A crashed car is converted, right after the substep in which it touched, to a
  ``KINEMATIC`` body with zero velocity: infinitely massive and never moving again (other cars
  collide with it as with a parked car; that counts as a car–car contact).  Kinematic bodies
  stay in Chipmunk's dynamic-body array at the same place, so the native body iteration order
  used by :mod:`pymunk.batch` never changes (converting to ``STATIC`` would swap-remove it and
  reorder the records).  Crashed cars get zero commands.

Car model (SI units: m, s, kg, N, rad)
--------------------------------------
Heading θ, forward unit vector e = (cos θ, sin θ), left unit vector n = (−sin θ, cos θ),
velocity v of the body centre (= centre of mass), yaw rate ω, steering angle δ of the front
wheels, a = wheelbase / 2, g = :data:`GRAVITY`.  Commands per car: throttle u ∈ [−1, 1] and
steer s ∈ [−1, 1].  In each substep (dt = physics_dt / substeps), all cars at once in numpy:

1. Steering servo: δ ← δ + clip(s·max_steer − δ, ±:data:`STEER_RATE`·dt).
2. Longitudinal force along e, at the centre, with v_x = v·e (signed speed):
   F_x = u·engine_force − :data:`ROLLING_RESISTANCE`·m·g·clip(v_x / :data:`ROLLING_V_EPS`, ±1).
   Speed governor: if the predicted speed v_x + F_x·dt/m leaves [−max_speed, max_speed], F_x is
   replaced by m·(clip(v_pred, ±max_speed) − v_x)/dt, limited to ±tyre_grip·m·g (the engine is
   cut, and a brake holds the speed at the limit; a car already faster is braked back).
3. Lateral tyre forces per axle.  Axle points r_f = +a·e, r_r = −a·e; their velocities
   v_p = v + ω × r_p.  Front wheel lateral axis n_f = n rotated by δ; rear n_r = n.
   Lateral slip speed σ = v_p·n_axle; force F = clip(−cornering_stiffness·σ, ±F_max)·n_axle with
   F_max = tyre_grip·m·g/2 per axle: when it saturates, the axle skids.
4. Net force F_x·e + F_f + F_r and torque r_f × F_f + r_r × F_r are written to all bodies with one
   ``pymunk.batch.set_space_bodies`` (FORCE | TORQUE) call, then ``space.step(dt)``.
   Chipmunk integrates semi-implicitly (v then x).

Longitudinal and lateral tyre limits are independent (no friction circle); no load transfer,
no aerodynamic drag.  The tyre forces are explicit: stability needs roughly
dt·2·cornering_stiffness/m < 1 and dt·2·cornering_stiffness·a²/I < 1 (0.27 and 0.54 with the
defaults).  At low speed and full steering the centre moves on a circle of radius
``CarParams.min_turn_radius`` (kinematic bicycle), ω = v·tan δ / wheelbase (rear-axle speed).

Contacts are discrete: at first contact a car has moved into the other shape by at most its
closing speed × dt; :func:`collision_slop` is chosen as 2·max_speed·dt so that head-on contacts
of two cars at full speed stay within the slop.  Chipmunk does not push overlaps shallower than
the slop apart, so overlaps stay ≤ slop afterwards.

Performance: per substep, one compiled pass over the cars for steps 1–4
(:mod:`~voroflock_env.dynamics._car_kernels`, bit for bit the numpy formulation's arithmetic; the
trigonometry stays numpy's, five calls), one batched get (skipped when the tracker's read of
the same state is still current) and one batched set; no per-body Python callbacks (collision
callbacks run only at begin events).  Waypoint mode drives a control period through
:meth:`CarWorld.drive`: per physics step one compiled pass for the tracker and the commands,
per substep one for the force law, and pymunk's batch get, set and ``cpSpaceStep`` called
straight through its cffi library (:class:`_DirectBatch`): a 20-car control period's physics
takes 4.8 ms instead of 16.1 through :meth:`CarWorld.step` (medians, same run), the same motion.

Pickling
--------
A :class:`CarWorld` pickles and deep-copies at any point (after construction, mid-run, with cars
in contact, after crashes), and a copy continues bit for bit like the original for the same
commands.  It uses pymunk's own pickling of the space: bodies (with their type, so crashed
cars stay kinematic), shapes (with their hash ids), the cached arbiters with their accumulated
impulses, time stamps, and the collision handlers (bound methods of the world, so a pickle of
the space drags the world along).  The cffi :mod:`pymunk.batch` buffers and the record map are
not pickled; they are rebuilt on the first read after unpickling.  pymunk re-creates a ``Poly``
through the convex hull, which starts the vertex ring at another corner than
``Poly.create_box``: the native order is put back with ``unsafe_set_vertices`` (the order shows
in the last bits of contact points).

Chipmunk state that pymunk cannot carry over makes a restored space differ from its source in
the last bits at the next contact (first difference measured 1e-12 m, growing chaotically in a
crowd of colliding cars): the dynamic spatial index (a bounding-box tree whose shape and pair
cache depend on the history of the run), the bias velocities the solver leaves on the bodies
for the next step, and the state of arbiters cached after their shapes separated (pymunk puts
every restored arbiter in the active list, so a pair that separated less than
``collision_persistence`` substeps before the pickle and touches again right after it fires no
second begin event).  Restoring is a fixed point, though: a copy of a restored world continues
bit for bit like it.  So ``__getstate__`` first *rebases* a world that has stepped since its
construction (or its last rebase) on its own restored copy (a pickle round trip), and the
original and all its copies continue alike.  The price: pickling or copying a world that has
stepped perturbs its future at the next contact compared to a twin that was never pickled
(and to copies taken before its last step); without contacts, nothing changes.  A world that
has not stepped since its construction or last rebase restores exactly and is not rebased.
"""

from __future__ import annotations

import pickle
from typing import Callable, Optional

import numpy as np
import pymunk
import pymunk.batch as pb

from .._lazy import car_kernels as _car_kernels
from ..errors import ConfigError
from .car_params import CarParams

__all__ = [
    "CarWorld",
    "collision_slop",
    "CAR",
    "OBSTACLE",
    "WALL",
    "GRAVITY",
    "STEER_RATE",
    "ROLLING_RESISTANCE",
    "ROLLING_V_EPS",
    "CAR_FRICTION",
    "SEGMENT_RADIUS",
]

#: Collision types.
CAR, OBSTACLE, WALL = 1, 2, 3
#: m/s².
GRAVITY = 9.81
#: Steering servo rate limit (rad/s): full lock 0.5 rad in 0.125 s.
STEER_RATE = 4.0
#: Rolling-resistance coefficient (force / (m·g)).
ROLLING_RESISTANCE = 0.02
#: Speed (m/s) below which rolling resistance is scaled down linearly (no chatter at rest).
ROLLING_V_EPS = 0.05
#: Coulomb friction of car shapes (car–car sliding contacts).
CAR_FRICTION = 0.5
#: Radius of obstacle and wall segments (m).
SEGMENT_RADIUS = 0.0

_F = pb.BodyFields
_GET_FIELDS = _F.ANGLE | _F.POSITION | _F.VELOCITY | _F.ANGULAR_VELOCITY
_SET_FIELDS = _F.FORCE | _F.TORQUE


#: Attributes derived from the space by :meth:`CarWorld._setup_batch` (cffi batch buffers and
#: the record map): not pickled, rebuilt on first use after unpickling.
_DERIVED = ("_get_buf", "_set_buf", "_set_arr", "_n_records", "_rec", "_rec_is_prefix", "_direct")


def _clip(x, lo, hi):
    """np.clip for scalar bounds, at half its call overhead."""
    return np.minimum(np.maximum(x, lo), hi)


def collision_slop(params: CarParams) -> float:
    """Allowed overlap (m) of the space: the closing distance of two cars at full speed in one substep."""
    return 2.0 * params.max_speed * params.physics_dt / params.substeps


def _rings(geom):
    """Coordinate arrays of every ring of a (Multi)Polygon."""
    if geom.is_empty:
        return
    if geom.geom_type == "Polygon":
        yield np.asarray(geom.exterior.coords, float)
        for ring in geom.interiors:
            yield np.asarray(ring.coords, float)
    elif hasattr(geom, "geoms"):
        for g in geom.geoms:
            yield from _rings(g)
    else:
        raise ConfigError(f"obstacles: expected polygons, got {geom.geom_type}")


def recorded_drive(world, controller, n_physics_steps: int) -> np.ndarray:
    """``world.step(controller=controller)`` for ``n_physics_steps`` physics steps (a
    :class:`CarWorld` or :class:`~voroflock_env.dynamics.car_kinematic.KinematicCars`), returning
    the (n_physics_steps + 1, N, 2) centres before every physics step and at the end."""
    traj = []

    def ctrl(w):
        traj.append(np.asarray(w.positions, float))
        return controller(w)

    world.step(None, None, n_physics_steps=int(n_physics_steps), controller=ctrl)
    traj.append(np.asarray(world.positions, float))
    return np.asarray(traj)


class _DirectBatch:
    """pymunk's batch read and write of the car records and its space step, called straight
    through its cffi library: the same C calls as ``pymunk.batch.get_space_bodies`` /
    ``set_space_bodies`` and ``Space.step``, without their per-call Python (a new cffi struct per
    call, the locking and the add/remove queues of a step, which this world never uses): at 20
    cars the read takes 0.75 µs instead of 4.3 (with the record view), the step 3.2 instead of 5.6.

    ``records`` is an (n_records, stride) view of the read buffer's memory: the buffer grows on
    its first fill only (the same bodies are read in the same order every time), so after
    :meth:`make` has filled it twice and seen the same memory, every :meth:`get` rewrites the view
    in place.  :meth:`make` returns None where pymunk's internals are not as expected (another
    pymunk version): then :meth:`CarWorld.drive` takes the public API.
    """

    __slots__ = ("records", "get", "set", "step")

    @classmethod
    def make(cls, space, get_buf, set_buf, n_records: int, stride: int):
        try:
            from pymunk._chipmunk import ffi, lib

            raw = space._space
            get_arr, set_arr = get_buf._float_arr, set_buf._float_arr
            get_data = ffi.new("pmBatchedData *")
            get_data.fields = _GET_FIELDS.value
            get_data.floatArray = get_arr
            get_data.intArray = get_buf._int_arr
            set_data = ffi.new("pmBatchedData *")
            set_data.fields = _SET_FIELDS.value
            set_data.floatArray = set_arr
            set_data.intArray = set_buf._int_arr
            get_fn = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
            set_fn = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
            each, step_fn = lib.cpSpaceEachBody, lib.cpSpaceStep
        except (ImportError, AttributeError, TypeError):  # pragma: no cover - another pymunk
            return None
        size = n_records * stride
        pointers = []
        for _ in range(2):
            get_arr.num = 0
            each(raw, get_fn, get_data)
            if get_arr.num != size:  # pragma: no cover - another pymunk
                return None
            pointers.append(int(ffi.cast("uintptr_t", get_arr.arr)))
        if pointers[0] != pointers[1]:  # pragma: no cover - the buffer still moves
            return None
        self = cls()
        # keeps the buffer's memory alive through the Buffer the world holds
        self.records = np.frombuffer(ffi.buffer(get_arr.arr, 8 * size), dtype=np.float64).reshape(n_records, stride)
        set_num = set_arr.num

        def get():
            get_arr.num = 0
            each(raw, get_fn, get_data)

        def put():
            set_arr.num = 0  # the setter reads the records from the start
            each(raw, set_fn, set_data)
            set_arr.num = set_num

        def step(dt):
            step_fn(raw, dt)

        self.get, self.set, self.step = get, put, step
        return self


class CarWorld:
    """N cars among polygon obstacles in a bounded map.

    Parameters
    ----------
    params : CarParams
    bounds : (xmin, ymin, xmax, ymax)
        Map bounds (m); walls along them.
    obstacles : list of shapely Polygon (or MultiPolygon)
        Ditches; their true outlines (all rings) become static segments.
    positions : (N, 2) array
        Initial centres (m).
    headings : (N,) array
        Initial headings (rad).

    Notes
    -----
    Records of :mod:`pymunk.batch` come in Chipmunk's native body order (the cars' dynamic
    array in insertion order, then static bodies); the map from records to car indices is
    computed once from BODY_ID (``self._rec``) and checked on construction.
    """

    def __init__(self, params: CarParams, bounds, obstacles, positions, headings) -> None:
        self.params = params
        p = np.asarray(positions, float)
        h = np.asarray(headings, float)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ConfigError(f"positions: expected shape (N, 2), got {p.shape}")
        if h.shape != (len(p),):
            raise ConfigError(f"headings: expected shape ({len(p)},), got {h.shape}")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(h))):
            raise ConfigError("positions/headings: expected finite values")
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        if not (xmin < xmax and ymin < ymax):
            raise ConfigError(f"bounds: expected xmin < xmax and ymin < ymax, got {bounds!r}")
        self.bounds = (xmin, ymin, xmax, ymax)
        self.n = n = len(p)
        self.dt = params.physics_dt / params.substeps

        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        space.collision_slop = collision_slop(params)
        self.space = space

        moment = pymunk.moment_for_box(params.mass, (params.length, params.width))
        self.bodies: list[pymunk.Body] = []
        self.shapes: list[pymunk.Poly] = []
        self._car_of_shape: dict = {}
        for i in range(n):
            body = pymunk.Body(params.mass, moment)
            body.position = (float(p[i, 0]), float(p[i, 1]))
            body.angle = float(h[i])
            shape = pymunk.Poly.create_box(body, (params.length, params.width))
            shape.friction = CAR_FRICTION
            shape.elasticity = 0.0
            shape.collision_type = CAR
            space.add(body, shape)
            self.bodies.append(body)
            self.shapes.append(shape)
            self._car_of_shape[shape] = i

        sb = space.static_body
        self.static_shapes: list[pymunk.Segment] = []
        for poly in obstacles:
            for ring in _rings(poly):
                for a, b in zip(ring[:-1], ring[1:]):
                    if np.array_equal(a, b):
                        continue
                    self._add_segment(sb, a, b, OBSTACLE)
        corners = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
        for k in range(4):
            self._add_segment(sb, corners[k], corners[(k + 1) % 4], WALL)

        self._register_handlers()
        lay = pb.get_body_layout(_GET_FIELDS)
        self._col = {f: lay[f][0] for f in (_F.ANGLE, _F.POSITION, _F.VELOCITY, _F.ANGULAR_VELOCITY)}
        self._stride = lay.float_stride
        slay = pb.get_body_layout(_SET_FIELDS)
        assert slay[_F.FORCE][0] == 0 and slay[_F.TORQUE][0] == 2 and slay.float_stride == 3
        self._setup_batch()

        self._steer = np.zeros(n)
        self._crashed = np.zeros(n, dtype=bool)
        self._crashed_step = np.zeros(n, dtype=bool)
        self._pending: list[int] = []
        self._contacts_car = np.zeros(n, dtype=np.int64)
        self._contacts_car_step = np.zeros(n, dtype=np.int64)
        self.contacts_total = 0
        self.contacts_step = 0
        self.time = 0.0
        self.physics_steps = 0
        self._cache: Optional[np.ndarray] = None
        #: True while restoring a pickled copy reproduces this world exactly (see __getstate__).
        self._fresh = True

        # Constants of the force model.
        m = params.mass
        self._a = 0.5 * params.wheelbase
        self._f_axle = params.tyre_grip * GRAVITY * m / 2.0
        self._f_long_max = params.tyre_grip * GRAVITY * m
        self._f_roll = ROLLING_RESISTANCE * m * GRAVITY
        self._dv_step = self.dt / m

    def _setup_batch(self) -> None:
        """Batch buffers and the record <-> car map (derived from the space; rebuilt on unpickling)."""
        n = self.n
        self._get_buf = pb.Buffer()
        pb.get_space_bodies(self.space, _F.BODY_ID, self._get_buf)
        ids = np.frombuffer(self._get_buf.int_buf(), dtype=np.uintp).copy()
        self._n_records = len(ids)
        where = {int(bid): k for k, bid in enumerate(ids)}
        self._rec = np.array([where[b.id] for b in self.bodies], dtype=np.intp)
        # Cars are usually the first N records in order: then views replace fancy indexing.
        self._rec_is_prefix = bool(np.array_equal(self._rec, np.arange(n)))
        self._set_arr = np.zeros((self._n_records, 3))  # fx, fy, torque per record
        self._set_buf = pb.Buffer()
        self._set_buf.set_float_buf(self._set_arr)
        self._direct = _DirectBatch.make(self.space, self._get_buf, self._set_buf, self._n_records, self._stride)

    # ------------------------------------------------------------------ pickling
    # See "Pickling" in the module docstring.
    def _register_handlers(self) -> None:
        space = self.space
        space.on_collision(CAR, OBSTACLE, begin=self._on_crash)
        space.on_collision(CAR, WALL, begin=self._on_crash)
        space.on_collision(CAR, CAR, begin=self._on_contact)

    def _plain_state(self) -> dict:
        state = {k: v for k, v in self.__dict__.items() if k not in _DERIVED}
        state["_car_vertices"] = [[tuple(v) for v in s.get_vertices()] for s in self.shapes]
        return state

    def _rebase(self) -> None:
        """Replace the space (and bodies, shapes) by a pickled copy of themselves; see above."""
        self._fresh = True  # the nested __getstate__ returns the plain state
        try:
            twin = pickle.loads(pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL))
        except BaseException:
            self._fresh = False
            raise
        self.__dict__.clear()
        self.__dict__.update(twin.__dict__)
        self._register_handlers()  # the twin's handlers are bound to the twin

    def __getstate__(self) -> dict:
        """State for pickle / deepcopy; rebases a world that has stepped (module docstring)."""
        if not self._fresh:
            self._rebase()
        return self._plain_state()

    def __setstate__(self, state: dict) -> None:
        verts = state.pop("_car_vertices", ())
        self.__dict__.update(state)
        # pymunk re-creates a Poly from its vertices through the convex hull, which starts the
        # ring at another corner than Poly.create_box: put the native vertex order back (the
        # collision code walks the ring, so the order shows in the last bits of contacts).
        for shape, v in zip(self.shapes, verts):
            shape.unsafe_set_vertices(v)
        # The batch buffers are rebuilt on the first read of the records (_records): when a
        # pickle starts from the bare space (whose collision handlers are bound methods of
        # this world), this runs before the space has its bodies back.
        for k in _DERIVED:
            self.__dict__[k] = None

    def _add_segment(self, body, a, b, ctype) -> None:
        seg = pymunk.Segment(body, (float(a[0]), float(a[1])), (float(b[0]), float(b[1])), SEGMENT_RADIUS)
        seg.collision_type = ctype
        seg.friction = CAR_FRICTION
        seg.elasticity = 0.0
        self.space.add(seg)
        self.static_shapes.append(seg)

    # ----------------------------------------------------------------- callbacks
    def _car_index(self, arbiter) -> int:
        a, b = arbiter.shapes
        return self._car_of_shape[a] if a.collision_type == CAR else self._car_of_shape[b]

    def _on_crash(self, arbiter, space, data) -> None:
        i = self._car_index(arbiter)
        if not self._crashed[i]:
            self._crashed[i] = True
            self._crashed_step[i] = True
            self._pending.append(i)

    def _on_contact(self, arbiter, space, data) -> None:
        a, b = arbiter.shapes
        self.contacts_total += 1
        self.contacts_step += 1
        for s in (a, b):
            i = self._car_of_shape[s]
            self._contacts_car[i] += 1
            self._contacts_car_step[i] += 1

    def _freeze_pending(self) -> None:
        for i in self._pending:
            body = self.bodies[i]
            body.body_type = pymunk.Body.KINEMATIC  # also zeroes velocity and angular velocity
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
        self._pending.clear()

    # --------------------------------------------------------------------- state
    def _records(self) -> np.ndarray:
        """(N, stride) native-order records of the cars: angle, x, y, vx, vy, ω (a fresh read)."""
        buf = self._get_buf
        if buf is None:  # first read after unpickling
            self._setup_batch()
            buf = self._get_buf
        buf.clear()
        pb.get_space_bodies(self.space, _GET_FIELDS, buf)
        rec = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, self._stride)
        return rec[: self.n] if self._rec_is_prefix else rec[self._rec]

    def _state(self) -> np.ndarray:
        if self._cache is None:
            self._cache = np.array(self._records())  # copy: the buffer is reused
        return self._cache

    @property
    def positions(self) -> np.ndarray:
        c = self._col[_F.POSITION]
        return self._state()[:, c : c + 2].copy()

    @property
    def headings(self) -> np.ndarray:
        return self._state()[:, self._col[_F.ANGLE]].copy()

    @property
    def velocities(self) -> np.ndarray:
        c = self._col[_F.VELOCITY]
        return self._state()[:, c : c + 2].copy()

    @property
    def speeds(self) -> np.ndarray:
        """Signed speed along the heading (m/s)."""
        s = self._state()
        th = s[:, self._col[_F.ANGLE]]
        c = self._col[_F.VELOCITY]
        return s[:, c] * np.cos(th) + s[:, c + 1] * np.sin(th)

    @property
    def yaw_rates(self) -> np.ndarray:
        return self._state()[:, self._col[_F.ANGULAR_VELOCITY]].copy()

    @property
    def steering(self) -> np.ndarray:
        """Current front-wheel angle δ (rad)."""
        return self._steer.copy()

    @property
    def crashed(self) -> np.ndarray:
        return self._crashed.copy()

    @property
    def crashed_step(self) -> np.ndarray:
        """Cars that crashed during the last :meth:`step` call."""
        return self._crashed_step.copy()

    @property
    def contacts_per_car(self) -> np.ndarray:
        """Car–car begin events each car took part in, in total."""
        return self._contacts_car.copy()

    @property
    def contacts_per_car_step(self) -> np.ndarray:
        """Car–car begin events each car took part in during the last :meth:`step` call."""
        return self._contacts_car_step.copy()

    def car_polygons(self) -> np.ndarray:
        """(N, 4, 2) footprint corners, counter-clockwise from front-right."""
        s = self._state()
        th = s[:, self._col[_F.ANGLE]]
        c = self._col[_F.POSITION]
        hl, hw = 0.5 * self.params.length, 0.5 * self.params.width
        local = np.array([[hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw]])
        cos, sin = np.cos(th)[:, None], np.sin(th)[:, None]
        x = s[:, c, None] + cos * local[None, :, 0] - sin * local[None, :, 1]
        y = s[:, c + 1, None] + sin * local[None, :, 0] + cos * local[None, :, 1]
        return np.stack([x, y], axis=-1)

    def penetration(self) -> np.ndarray:
        """(N,) deepest overlap (m) of each car with obstacles, walls or other cars right now.

        From Chipmunk's contact points of ``space.shape_query`` (works for crashed, kinematic
        cars too, unlike arbiters).  For tests; not fast.
        """
        out = np.zeros(self.n)
        for i, shape in enumerate(self.shapes):
            for info in self.space.shape_query(shape):
                for pt in info.contact_point_set.points:
                    # The sign of ContactPoint.distance depends on the shape order here
                    # (Poly-vs-Segment comes back positive); points exist only for overlaps.
                    out[i] = max(out[i], abs(pt.distance))
        return out

    # ---------------------------------------------------------------------- step
    def step(
        self,
        throttle=None,
        steer=None,
        n_physics_steps: int = 1,
        controller: Optional[Callable[["CarWorld"], tuple]] = None,
    ) -> None:
        """Advance ``n_physics_steps`` physics steps of ``params.substeps`` pymunk steps each.

        ``throttle`` and ``steer`` (N,) in [−1, 1] (clipped) are held for all of them unless
        ``controller(world) -> (throttle, steer)`` is given: it is called before every physics
        step and overrides them.  Crashed cars get zero commands.
        """
        self._fresh = False
        self._crashed_step[:] = False
        self._contacts_car_step[:] = 0
        self.contacts_step = 0
        if controller is None:
            thr, st = self._commands(throttle, steer)
        for _ in range(int(n_physics_steps)):
            if controller is not None:
                thr, st = self._commands(*controller(self))
            elif self._crashed.any():
                thr = np.where(self._crashed, 0.0, thr)
                st = np.where(self._crashed, 0.0, st)
            for _ in range(self.params.substeps):
                self._substep(thr, st)
            self.physics_steps += 1

    def drive(self, tracker, n_physics_steps: int) -> np.ndarray:
        """Advance ``n_physics_steps`` physics steps commanded by ``tracker`` (a
        :class:`~voroflock_env.dynamics.car_tracker.WaypointTracker` of these cars): the same
        motion as ``step(controller=tracker)``, bit for bit where numpy's trigonometry is the C
        library's (tests/test_car_kernels.py), at a fraction of the cost — per physics step one
        compiled pass for the tracker and the commands, per substep one for the force law, and
        pymunk's batch read and write and step called straight through its cffi library.

        Returns the (n_physics_steps + 1, N, 2) centres before every physics step and at the end.
        Falls back to :meth:`step` where pymunk's internals are not the expected ones.
        """
        steps = int(n_physics_steps)
        if self._get_buf is None:  # first use after unpickling
            self._setup_batch()
        direct = self._direct
        if direct is None:
            return recorded_drive(self, tracker, steps)
        self._fresh = False
        self._crashed_step[:] = False
        self._contacts_car_step[:] = 0
        self.contacts_step = 0
        prm, t = self.params, tracker
        rows, col = self._rec, self._col
        ca, cp, cv, cw = col[_F.ANGLE], col[_F.POSITION], col[_F.VELOCITY], col[_F.ANGULAR_VELOCITY]
        rec = direct.records
        direct.get()
        traj = np.empty((steps + 1, self.n, 2))
        thr, st = np.empty(self.n), np.empty(self.n)
        dt, rate, set_arr = self.dt, STEER_RATE * self.dt, self._set_arr
        lo, hi = t.lookahead
        track, forces = _car_kernels.track_command, _car_kernels.substep_forces
        for k in range(steps):
            if not track(rec, rows, ca, cp, cv, cw, t._paths, t._arcs, t._tangents, t.sdir, t.seg_end_of, t.last,
                         t.plans.kappa, t.idx, t.start, t.end, t.launched, t.done, t.flowing, t.end_speed, t.cruise,
                         t.deadline, t.elapsed, t._any_flow, t.b, prm.wheelbase, prm.physics_dt, t.a_brake,
                         prm.max_speed, t.gain, prm.mass, prm.engine_force, t.lateral_accel, lo, hi, t.window,
                         t.la_window, t.cusp_tol, t.end_tol, t.stop_speed, t.steer_tol, prm.max_steer, self._steer,
                         self._crashed, thr, st, traj, k, t.shield_on, t.halted, t.shield_centres, t.shield_table,
                         t.shield_inner, t.shield_decel, t.shield_pad, t.shield_lag, t.shield_arc_step,
                         t.shield_full_speed):
                self._cache = None
                raise ValueError("throttle/steer: expected finite commands")
            t.elapsed += prm.physics_dt
            for j in range(prm.substeps):
                if j:
                    direct.get()
                forces(rec, rows, ca, cv, cw, self._steer, st, rate, thr, set_arr, prm.engine_force, self._f_roll,
                       1.0 / ROLLING_V_EPS, self._dv_step, prm.max_speed, self._f_long_max, self._a,
                       -prm.cornering_stiffness, self._f_axle)
                direct.set()
                direct.step(dt)
                self.time += dt
                if self._pending:
                    self._freeze_pending()
            direct.get()
            self.physics_steps += 1
        self._cache = None
        traj[steps] = rec[rows, cp: cp + 2]
        return traj

    def _commands(self, throttle, steer):
        n = self.n
        if throttle is not None and steer is not None:
            a, b = np.asarray(throttle), np.asarray(steer)
            if a.shape == b.shape == (n,) and a.dtype == b.dtype == np.float64:
                # the controller's path, every physics step: one compiled pass (the same values)
                thr, st = np.empty(n), np.empty(n)
                if not _car_kernels.commands(a, b, self.params.max_steer, self._crashed, thr, st):
                    raise ValueError("throttle/steer: expected finite commands")
                return thr, st
        thr = np.zeros(n) if throttle is None else np.broadcast_to(np.asarray(throttle, float), (n,))
        st = np.zeros(n) if steer is None else np.broadcast_to(np.asarray(steer, float), (n,))
        if not (np.isfinite(thr).all() and np.isfinite(st).all()):
            raise ValueError("throttle/steer: expected finite commands")
        thr = _clip(thr, -1.0, 1.0)  # fresh arrays
        st = _clip(st, -1.0, 1.0) * self.params.max_steer
        if self._crashed.any():
            thr[self._crashed] = 0.0
            st[self._crashed] = 0.0
        return thr, st

    def _substep(self, thr: np.ndarray, delta_cmd: np.ndarray) -> None:
        prm = self.params
        dt = self.dt
        # the state as the last read left it (the tracker reads it before every physics step;
        # nothing moved since) or a fresh read (which also rebuilds the batch buffers after unpickling)
        rec = self._cache if self._cache is not None and self._get_buf is not None else self._records()
        col = self._col
        th = rec[:, col[_F.ANGLE]]
        cp = col[_F.VELOCITY]
        vx, vy = rec[:, cp], rec[:, cp + 1]
        w = rec[:, col[_F.ANGULAR_VELOCITY]]
        # 1. steering servo, then the angles; the trigonometry is numpy's (module _car_kernels)
        delta = self._steer
        front = np.empty(self.n)
        _car_kernels.servo_angles(th, delta, delta_cmd, STEER_RATE * dt, front)
        c, s = np.cos(th), np.sin(th)
        cd, sd = np.cos(front), np.sin(front)
        # 2.-4. longitudinal force and governor, lateral tyre forces, net force and torque
        out = self._set_arr[: self.n] if self._rec_is_prefix else np.empty((self.n, 3))
        _car_kernels.tyre_forces(vx, vy, w, c, s, cd, sd, np.cos(delta), thr, out, prm.engine_force,
                                 self._f_roll, 1.0 / ROLLING_V_EPS, self._dv_step, prm.max_speed,
                                 self._f_long_max, self._a, -prm.cornering_stiffness, self._f_axle)
        if not self._rec_is_prefix:
            self._set_arr[self._rec] = out
        pb.set_space_bodies(self.space, _SET_FIELDS, self._set_buf)
        self.space.step(dt)
        self.time += dt
        self._cache = None
        if self._pending:
            self._freeze_pending()
