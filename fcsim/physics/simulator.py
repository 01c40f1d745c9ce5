"""The simulated vehicle: state, rotor faults (propeller and motor), wind, sensors, touchdown records.

The simulator advances by whole flight-controller periods; inside, the jitted RK4 runs at the physics rate
(default 1 kHz). It reads no clock: time is the step count times dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fcsim.physics import dynamics as dyn
from fcsim.physics.environment import NO_NOISE, GustProcess, NormalDraws, SensorNoise, Wind
from fcsim.physics.faults import MotorFaults
from firmware_py.airframe import Airframe
from firmware_py.frames import SensorFrame, TruthFrame
from firmware_py.motor_faults import RotorFault

PHYSICS_RATE_HZ = 1000


@dataclass(frozen=True)
class Touchdown:
    """First ground contact after being airborne."""

    time_s: float
    vertical_speed_m_s: float  # downward speed at contact (positive = descending)
    horizontal_speed_m_s: float
    attitude: tuple[float, float, float, float]  # quaternion (w, x, y, z) at contact
    body_z_tilt_deg: float  # angle between body z and world z


_NO_DRAWS = np.zeros(15)
_NO_SIGMA = np.zeros(5)


def _fields(readings: np.ndarray) -> tuple[np.ndarray, ...]:
    """Views of a readings array (dyn.READINGS): position, velocity, attitude, rate, specific force, speeds."""
    p, v, q, w, f, s = dyn.READINGS
    return readings[p], readings[v], readings[q], readings[w], readings[f], readings[s]


class Simulator:
    """A quadrotor in the world. State layout: see fcsim.physics.dynamics."""

    def __init__(
        self,
        airframe: Airframe,
        *,
        seed: int = 0,
        wind: Wind | None = None,
        noise: SensorNoise = NO_NOISE,
        physics_rate_hz: int = PHYSICS_RATE_HZ,
    ) -> None:
        self.airframe = airframe
        self.wind = wind or Wind()
        self.noise = noise
        self._noisy = noise.enabled
        self._sigma = np.array(
            [noise.position_m, noise.velocity_m_s, noise.attitude_rad, noise.gyro_rad_s, noise.accel_m_s2]
        )
        self.dt = 1.0 / physics_rate_hz
        self.params = dyn.pack_params(airframe, self.wind.drag_n_s_m)
        rng = np.random.default_rng(seed)
        self._sensor_draws = NormalDraws(np.random.default_rng(rng.integers(2**63)), 15)
        self._gusts = GustProcess(self.wind, np.random.default_rng(rng.integers(2**63)))
        self._calm = self._gusts.calm
        self.state = np.zeros(dyn.STATE_SIZE)
        self.state[6] = 1.0
        self.effectiveness = np.ones(4)  # lambda_i: 1 healthy, 0 propeller lost
        self.motor_faults = MotorFaults(airframe, seed)  # draws from streams of its own, never from `rng`
        self.steps = 0
        self.touchdowns: list[Touchdown] = []
        self._airborne = False
        self._last_cmd = np.zeros(4)
        self._before = np.empty(dyn.STATE_SIZE)  # state before the step of a touchdown
        self._wind = np.asarray(self.wind.mean_m_s, dtype=float)
        self._period_s, self._period_steps = 0.0, 0  # advance's last duration (s) and its physics steps
        self.place_on_ground()

    # --- set-up -----------------------------------------------------------------------------------------
    def place_on_ground(self, x: float = 0.0, y: float = 0.0) -> None:
        """Rest level on the ground, rotors stopped."""
        a = self.airframe
        sag = a.weight_n / (4 * dyn.GROUND_STIFFNESS_N_M)
        self.state[:] = 0.0
        self.state[0:3] = (x, y, a.leg_height_m - sag)
        self.state[6] = 1.0
        self._airborne = False

    def place_in_hover(self, position_m: tuple[float, float, float]) -> None:
        """Level, at rest, rotors at hover thrust (all rotors healthy)."""
        self.place_in_flight(position_m)

    def place_in_flight(self, position_m: tuple[float, float, float],
                        velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
                        attitude: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
                        rate_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """In the air at position_m (m, world), moving at velocity_m_s (m/s, world), with attitude (unit quaternion
        w, x, y, z, body -> world) and body rates (rad/s, body FLU); every rotor at the thrust that carries the
        weight level (all rotors healthy)."""
        q = np.asarray(attitude, dtype=float)
        if q.shape != (4,) or abs(float(q @ q) - 1.0) > 1e-9:
            raise ValueError(f"attitude must be a unit quaternion (w, x, y, z), got {attitude!r}")
        self.state[:] = 0.0
        self.state[0:3] = position_m
        self.state[3:6] = velocity_m_s
        self.state[6:10] = q
        self.state[10:13] = rate_rad_s
        self.state[13:17] = self.airframe.weight_n / 4 / self.airframe.thrust_scale
        self._airborne = True

    # --- failures -----------------------------------------------------------------------------------------
    def set_effectiveness(self, rotor: int, value: float) -> None:
        """Set propeller effectiveness lambda of rotor 1..4 (0 = lost, 1 = healthy), from now on."""
        if rotor not in (1, 2, 3, 4):
            raise ValueError(f"rotor must be 1..4, got {rotor}")
        if not (0.0 <= value <= 1.0) or math.isnan(value):
            raise ValueError(f"effectiveness must be within [0, 1], got {value}")
        self.effectiveness[rotor - 1] = value

    def set_fault(self, rotor: int, fault: RotorFault) -> None:
        """Give rotor 1..4 a fault from now on (fcsim.physics.faults): OFF and PARTIAL set its effectiveness, the
        motor faults its command stage; OK makes it healthy again (effectiveness 1, no motor fault)."""
        self.set_effectiveness(rotor, fault.effectiveness)
        i = rotor - 1
        period = self._period_s or 1.0 / 500
        self.motor_faults.set(rotor, fault, float(self.state[13 + i]), float(self._last_cmd[i]), period)

    # --- time ---------------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.steps * self.dt

    def advance(self, thrust_cmd_n: np.ndarray, duration_s: float) -> None:
        """Hold the rotor thrust command (N, 0 = stop) for duration_s (a whole number of physics steps)."""
        if duration_s != self._period_s:
            self._period_s, self._period_steps = duration_s, int(round(duration_s / self.dt))
        steps = self._period_steps
        self._last_cmd = np.asarray(thrust_cmd_n, dtype=float)
        faults = self.motor_faults
        motor_cmd = faults.shape(self._last_cmd, duration_s) if faults.active else self._last_cmd
        if not self._calm:  # else the wind stays the mean
            self._wind = self._gusts.advance(steps * self.dt)
        before = self._before
        while steps > 0:
            # Touchdowns are found at the physics step, not at the end of the command period.
            done, touched, self._airborne = dyn.integrate_until_touchdown(
                self.state, motor_cmd, self.effectiveness, self.params, self._wind, self.dt, steps,
                self._airborne, before, faults.lag_scale)
            self.steps += done
            steps -= done
            if touched:
                self._record_touchdown(before)

    def _record_touchdown(self, before: np.ndarray) -> None:
        """Record the touchdown that happened during the last physics step; `before` is the free-flight state
        at its start. The ground's spring-damper already acts within that step, so the contact instant and
        the velocity there are extrapolated from `before` (free-flight acceleration, error O(dt^2))."""
        h0 = dyn.lowest_foot_height(before, self.params)
        h1 = dyn.lowest_foot_height(self.state, self.params)
        frac = min(max(h0 / (h0 - h1), 0.0), 1.0) if h0 > h1 else 1.0
        t_contact = frac * self.dt
        accel = dyn.derivative(before, before[13:17].copy(), self.effectiveness, self.params, self._wind)[3:6]
        v = before[3:6] + accel * t_contact
        R = dyn.rotation_matrix(before[6:10])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, R[2, 2]))))
        self.touchdowns.append(Touchdown((self.steps - 1) * self.dt + t_contact, -float(v[2]),
                                         float(math.hypot(v[0], v[1])), tuple(float(c) for c in before[6:10]),
                                         tilt))

    # --- observation --------------------------------------------------------------------------------------
    @property
    def on_ground(self) -> bool:
        return dyn.lowest_foot_height(self.state, self.params) <= 0.0

    def rotor_thrust_n(self) -> np.ndarray:
        """Thrust each rotor produces now, after propeller effectiveness and the airframe's thrust scale (N)."""
        return self.state[13:17] * self.effectiveness * self.airframe.thrust_scale

    def _readings(self, draws: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """dyn.sensor_readings of the current state, one new array laid out as dyn.READINGS; draws (15,) standard
        normals scaled by sigma (5,), both zero for the truth."""
        out = np.empty(dyn.READINGS_SIZE)
        dyn.sensor_readings(self.state, self.effectiveness, self.params, self._wind, draws, sigma, out)
        return out

    def sensor_readings(self) -> np.ndarray:
        """Noisy measurements of the current state in one new (dyn.READINGS_SIZE,) array laid out as
        dyn.READINGS: the order of a SensorFrame's fields, and of a SENSORS frame's body after t on the wire.
        Draws the next noise, as sensor_frame does."""
        return self._readings(self._sensor_draws.next() if self._noisy else _NO_DRAWS, self._sigma)

    def truth_readings(self) -> np.ndarray:
        """The current state without sensor noise, laid out as sensor_readings. Draws no random numbers and
        changes nothing, so calling it does not alter a seeded run."""
        return self._readings(_NO_DRAWS, _NO_SIGMA)

    def specific_force_body(self) -> np.ndarray:
        """Accelerometer truth: (acceleration + g e3) in body axes (m/s^2), contact and drag included."""
        return self.truth_readings()[dyn.READINGS[4]]

    def sensor_frame(self, seq: int) -> SensorFrame:
        """Noisy measurements of the current state (the flight controller's only view of it): sensor_readings,
        as views (called directly: this runs every tick)."""
        r = np.empty(dyn.READINGS_SIZE)
        dyn.sensor_readings(self.state, self.effectiveness, self.params, self._wind,
                            self._sensor_draws.next() if self._noisy else _NO_DRAWS, self._sigma, r)
        # The slices of dyn.READINGS, written out (a test checks they agree).
        return SensorFrame(seq, self.steps * self.dt, r[0:3], r[3:6], r[6:10], r[10:13], r[13:16], r[16:20])

    def truth_frame(self, seq: int) -> TruthFrame:
        """The current state without sensor noise (the sensor frame's readings with zero noise): position,
        velocity (world), unit attitude quaternion, body rates, specific force (body), rotor speeds.
        Draws no random numbers and changes nothing, so calling it does not alter a seeded run."""
        return TruthFrame(seq, self.time_s, *_fields(self.truth_readings()))
