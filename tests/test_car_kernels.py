"""The compiled car loops (voroflock_env.dynamics._car_kernels) equal the numpy code they
replaced, bit for bit: the tyre-force law of a substep and the pure-pursuit tracker, checked
through whole control periods of the physics (forward and reverse segments, cusps, standstill
steering, flowing plans, crashes).  The oracle is tests/numpy_reference.py."""

import numpy as np
import pytest

import numpy_reference as ref
import voroflock_env
from baselines.policies import RandomPolicy, VoronoiPolicy
from voroflock_env.dynamics import car as car_module
from voroflock_env.dynamics.car import CarWorld
from voroflock_env.dynamics.car_params import CarParams
from voroflock_env.dynamics.car_tracker import WaypointTracker


def _numpy_substep(self, thr, delta_cmd):
    out = ref.car_forces(self, thr, delta_cmd)
    if not self._rec_is_prefix:
        self._set_arr[self._rec] = out
    car_module.pb.set_space_bodies(self.space, car_module._SET_FIELDS, self._set_buf)
    self.space.step(self.dt)
    self.time += self.dt
    self._cache = None
    if self._pending:
        self._freeze_pending()


@pytest.fixture
def numpy_cars(monkeypatch):
    """Switch the car simulation to the numpy formulation (for the oracle run)."""
    def use():
        monkeypatch.setattr(CarWorld, "_substep", _numpy_substep)
        monkeypatch.setattr(WaypointTracker, "__call__", ref.tracker_call)
    return use


def _world(seed, n=12):
    from shapely.geometry import Polygon

    rng = np.random.default_rng(seed)
    pos = np.stack(np.meshgrid(np.arange(4) * 2.0 + 4, np.arange(3) * 2.0 + 4), -1).reshape(-1, 2)[:n]
    obstacles = [Polygon([(11, 3), (13, 3), (13, 9), (11, 9)])]   # a ditch some cars drive into
    return CarWorld(CarParams(), (0.0, 0.0, 16.0, 14.0), obstacles, pos, rng.uniform(-np.pi, np.pi, n)), rng


def _drive(world, rng, steps):
    out = []
    for k in range(steps):
        if k % 25 == 0:
            thr, st = rng.uniform(-1, 1, (2, world.n))
        world.step(thr, st)
        out.append(np.concatenate([world.positions.ravel(), world.headings, world.speeds, world.steering]))
    return np.array(out), world.crashed, world.contacts_total


def test_tyre_forces_equal_numpy(numpy_cars):
    """Random commands for 400 physics steps (speed governor, skids, crashes into a ditch and
    car contacts included): positions, headings, speeds and steering equal the numpy force law's."""
    got = _drive(*_world(4), 400)
    numpy_cars()
    want = _drive(*_world(4), 400)
    assert np.array_equal(got[0], want[0])
    assert np.array_equal(got[1], want[1]) and got[2] == want[2]
    assert got[1].any() or got[2] > 0  # the run did reach crashes or contacts


def _episode(scenario, policy, steps, motion):
    env = voroflock_env.parallel_env(scenario, **{"dynamics": {"motion": motion}})
    obs, _ = env.reset(seed=3)
    policy.reset(env, seed=3)
    trace = []
    for _ in range(steps):
        if not env.agents:
            break
        obs, _, _, _, infos = env.step(policy.predict(obs))
        base = env.unwrapped
        trace.append(np.concatenate([base.positions.ravel(), base.headings]))
    return np.array(trace)


@pytest.mark.parametrize("scenario, policy, motion", [
    ("paper-fig6", "voronoi", "stop"),
    ("paper-fig6", "random", "stop"),      # random waypoints: reverse segments and cusps
    ("car-two-gaps", "voronoi", "flow"),   # flowing plans: the scheduled last segment
])
def test_tracked_control_periods_equal_numpy(numpy_cars, scenario, policy, motion):
    """Whole control periods (planner, tracker every physics step, physics): the cars' poses
    after every period equal the numpy tracker's and force law's, bit for bit."""
    make = (lambda: VoronoiPolicy()) if policy == "voronoi" else (lambda: RandomPolicy(seed=1))
    got = _episode(scenario, make(), 3, motion)
    numpy_cars()
    want = _episode(scenario, make(), 3, motion)
    assert got.shape == want.shape and len(got) == 3
    assert np.array_equal(got, want)
