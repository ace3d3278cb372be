#!/usr/bin/env python3
"""MuJoCo as the plant of planar-offboard (or of PX4), through PX4's simulator
MAVLink API as PX4-SITL_gazebo-classic's mavlink_interface speaks it.

The bridge LISTENS on TCP 127.0.0.1:4560+instance (--port, --instance) and the
autopilot connects (TCP_NODELAY). Every step it sends HIL_SENSOR (FRD IMU from
MuJoCo's accelerometer and gyro, baro from the standard atmosphere, a constant
magnetic field), HIL_STATE_QUATERNION (ground truth) and ODOMETRY (as
sim/src/ned.rs odometry() fills it; --no-odometry drops it), HIL_GPS at 10 Hz
of plant time and HEARTBEAT at 1 Hz of wall time. --sensor-noise SCALE > 0
puts PX4 gazebo-classic's sensor models on HIL_SENSOR and HIL_GPS, as
planar-sim's (sim/src/sensors.rs): IMU noise, magnetometer and baro noise at
their rates, HIL_GPS
at 5 Hz with its noise, drift and 0.12 s delay (docs/SIMULATORS.md). It answers to
HIL_ACTUATOR_CONTROLS: controls[i] = motor i's output u in [0, 1] (i < the
model's rotor count), motors off unless mode has 128 (armed), thrust_i =
CT (f u^2 + (1 - f) u), each following its command with a first-order lag.

Lockstep (default), as gazebo: until the first HIL_ACTUATOR_CONTROLS of a
connection the bridge steps on the wall clock (an autopilot that boots on the
simulator's clock needs time to run before it answers); from then on each
step waits for the HIL_ACTUATOR_CONTROLS whose time_usec is that step's
HIL_SENSOR time_usec or newer, applies it and steps MuJoCo by dt. --realtime:
wall-clock steps throughout, the last outputs held. A disconnecting autopilot
freezes the physics until the next one connects. See docs/MUJOCO.md."""
import argparse
import collections
import math
import os
import random
import select
import signal
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402,F401  (sets up MAVLink 2)
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
MODEL = os.path.join(ROOT, "assets", "mujoco", "planar_quad.xml")

SYSID, COMPID = 1, 51
G0 = 9.80665  # m/s^2 per g, for mG
EARTH_R = 6371000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH (m)
MAG_NED = (0.2154, 0.0068, 0.4262)  # gauss, roughly Zurich (PX4 SITL's home)
HOME = (47.397742, 8.545594, 488.0)
CSV_HEADER = "t,x,y,theta,vx,vy,omega,F,M,landed"  # planar-sim's Record::CSV_HEADER

# HIL_SENSOR fields_updated bits (PX4's SensorSource)
ACCEL, GYRO, MAG, BARO = 0x7, 0x38, 0x1C0, 0x1A00  # BARO = abs_pressure | pressure_alt | temperature
FIELDS = ACCEL | GYRO | MAG | BARO


def log(msg):
    print(f"mujoco_bridge: {msg}", file=sys.stderr, flush=True)


class Quad:
    """The MuJoCo model with PX4's motor model. Planar convention outside
    (x north, y up, theta = -FRD pitch), MuJoCo's inside."""

    def __init__(self, model=MODEL, ct=20.0, thr_mdl_fac=0.0, motor_tau=0.0, drag=0.0, x0=0.0, y0=0.0, theta0=0.0,
                 ground_offset=True, lag_pieces=0):
        import mujoco
        self.mj = mujoco
        self.m = mujoco.MjModel.from_xml_path(model)
        self.d = mujoco.MjData(self.m)
        m = self.m
        self.jx, self.jz, self.jp = (m.joint(n).qposadr[0] for n in ("x", "z", "pitch"))
        self.vx_, self.vz_, self.vp_ = (m.joint(n).dofadr[0] for n in ("x", "z", "pitch"))
        self.mass = float(m.body("quad").mass[0])
        self.inertia = float(m.body("quad").inertia[1])
        self.g = -float(m.opt.gravity[2])
        self.h0 = float(m.opt.timestep)  # the physics' nominal step
        self.n_rotors = m.nu
        # rotor arms along body x (PX4's CA_ROTORn_PX, FRD x = body x)
        self.px = [float(m.site_pos[m.actuator_trnid[i, 0]][0]) for i in range(m.nu)]
        self.ct, self.fac, self.tau = ct, thr_mdl_fac, motor_tau
        self.lag_pieces = lag_pieces
        for j in ("x", "z"):
            m.dof_damping[m.joint(j).dofadr[0]] = drag
        self.cmd = [0.0] * m.nu  # commanded thrust per rotor (N)
        self.actual = [0.0] * m.nu  # thrust each rotor gives now (N)
        self.ground_offset = 0.0
        if ground_offset:
            self._settle()
        self.reset(x0, y0, theta0)

    def _settle(self):
        """Drop the resting contact penetration: rest on the floor with the
        motors off and raise the floor by what the body sank."""
        d = self.d
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        d.ctrl[:] = 0.0
        for _ in range(int(1.0 / self.h0)):
            self.mj.mj_step(self.m, d)
        sink = -float(d.qpos[self.jz])
        floor = self.m.geom("floor").id
        self.m.geom_pos[floor][2] += sink
        self.ground_offset = sink
        self.mj.mj_resetData(self.m, d)

    def reset(self, x=0.0, y=0.0, theta=0.0, vx=0.0, vy=0.0, omega=0.0):
        d = self.d
        self.mj.mj_resetData(self.m, d)
        d.qpos[self.jx], d.qpos[self.jz], d.qpos[self.jp] = x, y, theta
        d.qvel[self.vx_], d.qvel[self.vz_], d.qvel[self.vp_] = vx, vy, omega
        self.cmd = [0.0] * self.n_rotors
        self.actual = [0.0] * self.n_rotors
        self.forward()

    # --- inputs -------------------------------------------------------
    def rel_thrust(self, u):
        return self.fac * u * u + (1.0 - self.fac) * u

    def set_outputs(self, controls, armed=True):
        """Motor outputs u_i in [0, 1] (NaN/inf as 0, clamped) to commanded
        thrusts; all off unless armed. Returns how many non-zero outputs lie
        past the model's rotors (the caller logs them)."""
        extra = sum(1 for v in controls[self.n_rotors:] if math.isfinite(v) and v != 0.0)
        for i in range(self.n_rotors):
            u = controls[i] if i < len(controls) else 0.0
            u = min(max(u, 0.0), 1.0) if math.isfinite(u) else 0.0
            self.cmd[i] = self.ct * self.rel_thrust(u) if armed else 0.0
        return extra

    def set_thrusts(self, thrusts):
        self.cmd = [float(t) for t in thrusts]

    def spin_up(self):
        """The rotors at their command at once (a start in flight)."""
        self.actual = list(self.cmd)
        self.forward()

    def command_fm(self):
        """(F, M) of the commanded thrusts, planar: F = sum T_i, M = -sum PX_i T_i."""
        return sum(self.cmd), -sum(p * t for p, t in zip(self.px, self.cmd))

    # --- physics ------------------------------------------------------
    def step(self, dt):
        """Advance by dt: physics steps of at most the model's timestep; the
        rotor thrusts move exactly (exponentially) toward the command. By
        default each physics step sees their mean over it; with lag_pieces
        N > 0 the step is cut into N pieces, each holding the thrusts' mean
        over it (planar-sim's discretisation is N = ceil(dt / tau) in 1..4)."""
        pieces = self.lag_pieces if (self.tau > 0.0 and self.lag_pieces > 0) else 0
        if pieces:
            hp = dt / pieces
            n = max(1, int(math.ceil(hp / self.h0 - 1e-9)))
            plan = [(hp, n)] * pieces
        else:
            n = max(1, int(math.ceil(dt / self.h0 - 1e-9)))
            plan = [(dt / n, 1)] * n
        for hp, n in plan:
            if self.tau > 0.0:
                k = math.exp(-hp / self.tau)
                mean = (1.0 - k) * self.tau / hp
            for i, t in enumerate(self.cmd):
                a = self.actual[i]
                if self.tau > 0.0:
                    self.d.ctrl[i] = t + (a - t) * mean
                    self.actual[i] = t + (a - t) * k
                else:
                    self.d.ctrl[i] = self.actual[i] = t
            self.m.opt.timestep = hp / n
            for _ in range(n):
                self.mj.mj_step(self.m, self.d)
        self.m.opt.timestep = self.h0
        self.forward()

    def forward(self):
        """Sensors for the state now, under the thrust the rotors give now."""
        for i, a in enumerate(self.actual):
            self.d.ctrl[i] = a
        self.mj.mj_forward(self.m, self.d)

    # --- outputs (planar) ---------------------------------------------
    def state(self):
        q, v = self.d.qpos, self.d.qvel
        return (float(q[self.jx]), float(q[self.jz]), float(q[self.jp]),
                float(v[self.vx_]), float(v[self.vz_]), float(v[self.vp_]))

    def imu(self):
        """(accel, gyro) in FRD from MuJoCo's sensors (FLU): m/s^2 (specific
        force: z = -9.81 level at rest) and rad/s."""
        s = self.d.sensordata
        a = self.m.sensor("accel").adr[0]
        w = self.m.sensor("gyro").adr[0]
        return ((float(s[a]), -float(s[a + 1]), -float(s[a + 2])),
                (float(s[w]), -float(s[w + 1]), -float(s[w + 2])))

    def on_ground(self):
        return self.d.ncon > 0

    def landed(self):
        """As planar-sim: resting on the ground, the thrust not lifting it."""
        f, _ = self.command_fm()
        return self.on_ground() and f * math.cos(self.state()[2]) <= self.mass * self.g


# --- the MAVLink side ----------------------------------------------------
def atmosphere(alt_amsl):
    """(abs_pressure hPa, temperature degC) of the standard atmosphere, as
    gazebo's barometer plugin."""
    t_local = 288.15 - 0.0065 * alt_amsl
    p = 101325.0 * (288.15 / t_local) ** -5.256
    return p / 100.0, t_local - 273.15


def geo(home, north, east, up):
    """(lat degE7, lon degE7, alt mm AMSL) of a NED offset from home (flat earth)."""
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(north / EARTH_R)
    lon = lon0 + math.degrees(east / (EARTH_R * math.cos(math.radians(lat0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((alt0 + up) * 1000.0))


def clamp16(v):
    return int(max(-32768, min(32767, round(v))))


class Messages:
    """The simulator's messages of one step, from a Quad's state."""

    def __init__(self, home=HOME, odometry=True, sensors=None):
        self.home = home
        self.odometry = odometry
        self.sensors = sensors  # a SensorModel, or None: the exact values (HIL_GPS at 10 Hz as the caller says)
        self.measured = None  # (t_usec, imu, baro, fix) of the last step measured: a resend says it again

    def step(self, mav, quad, t_usec, gps, dt=0.01):
        x, y, th, vx, vy, w = quad.state()
        pitch = -th
        c, s = math.cos(pitch), math.sin(pitch)
        acc, gyro = quad.imu()
        # body field: R^T m_ned, R = rotation by pitch about east
        mn, me, md = MAG_NED
        mag = (c * mn - s * md, me, s * mn + c * md)
        alt_amsl = self.home[2] + y
        p_hpa, temp = atmosphere(alt_amsl)
        if self.sensors is not None:
            self.sensor_step(mav, quad, t_usec, dt, acc, gyro, mag, alt_amsl, p_hpa, temp)
        else:
            mav.hil_sensor_send(t_usec, *acc, *gyro, *mag, p_hpa, 0.0, alt_amsl, temp, FIELDS, 0)
        self.truth(mav, quad, t_usec, acc, gps and self.sensors is None)

    def sensor_step(self, mav, quad, t_usec, dt, acc, gyro, mag, alt_amsl, p_hpa, temp):
        """HIL_SENSOR (and HIL_GPS when due) through the sensor model,
        measured once per step: a resend of the same step (the same t_usec)
        says the same values, without the fix."""
        x, y, th, vx, vy, w = quad.state()
        m = self.sensors
        if self.measured is None or self.measured[0] != t_usec:
            imu = m.imu(acc, gyro, dt)
            baro = m.baro(t_usec, alt_amsl, p_hpa, quad.g)
            if baro is not None:
                m.held_baro = baro
            mag_m = m.mag(t_usec, mag)
            if mag_m is not None:
                m.held_mag = mag_m
            fix = m.gps(t_usec, (x, 0.0, y), (vx, 0.0, vy), dt)
            self.measured = (t_usec, imu, baro, mag_m, fix)
            send_fix = fix is not None
        else:
            _, imu, baro, mag_m, fix = self.measured
            send_fix = False
        fields = ACCEL | GYRO | (MAG if mag_m is not None else 0) | (BARO if baro is not None else 0)
        pb, ab = m.held_baro if m.held_baro is not None else (p_hpa, alt_amsl)
        mg = m.held_mag if m.held_mag is not None else mag
        mav.hil_sensor_send(t_usec, *imu[0], *imu[1], *mg, pb, 0.0, ab, temp, fields, 0)
        if send_fix:
            t_fix, (n, e, u), (vn, ve, vu) = fix
            lat, lon, alt = geo(self.home, n, e, u)
            eph, epv = m.eph_epv(dt)
            speed = math.hypot(vn, ve)
            cog = int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000 if speed > 0.05 else 65535
            mav.hil_gps_send(t_fix, 3, lat, lon, alt, int(round(eph * 100)), int(round(epv * 100)),
                             int(min(round(speed * 100), 65534)), clamp16(vn * 100), clamp16(ve * 100),
                             clamp16(-vu * 100), cog, 10, 0, 0)

    def truth(self, mav, quad, t_usec, acc, gps):
        x, y, th, vx, vy, w = quad.state()
        pitch = -th
        c, s = math.cos(pitch), math.sin(pitch)
        q = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
        lat, lon, alt = geo(self.home, x, 0.0, y)
        vn, vd = vx, -vy
        mav.hil_state_quaternion_send(t_usec, q, 0.0, -w, 0.0, lat, lon, alt,
                                      clamp16(vn * 100), 0, clamp16(vd * 100), 0, 0,
                                      clamp16(acc[0] / G0 * 1000), clamp16(acc[1] / G0 * 1000),
                                      clamp16(acc[2] / G0 * 1000))
        if self.odometry:
            vbx, vbz = c * vn - s * vd, s * vn + c * vd  # body FRD velocity, as ned.rs
            nan = [float("nan")] * 21
            mav.odometry_send(t_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                              x, 0.0, -y, q, vbx, 0.0, vbz, 0.0, -w, 0.0, nan, nan, 0,
                              mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
        if gps:
            speed = abs(vn)
            cog = int(round(math.degrees(math.atan2(0.0, vn)) * 100)) % 36000 if speed > 0.05 else 65535
            mav.hil_gps_send(t_usec, 3, lat, lon, alt, 30, 40, int(min(speed * 100, 65534)),
                             clamp16(vn * 100), 0, clamp16(vd * 100), cog, 10, 0, 0)


class SensorModel:
    """The sensor models of PX4's gazebo-classic simulators as
    sim/src/sensors.rs has them (the same parameters, discretisation and
    timing; its own generator, so not the same draws): the IMU of
    gazebo_imu_plugin.cpp, the GPS of gazebo_gps_plugin.cpp, the barometer of
    gazebo_barometer_plugin.cpp, every amplitude times `scale`."""

    # include/gazebo_imu_plugin.h:38-54 (iris runs these since #1065)
    GYRO = dict(density=0.0008726646, walk=0.0, tau=1000.0, turn_on=0.0)
    ACCEL = dict(density=0.00637, walk=0.0, tau=300.0, turn_on=0.0)
    # include/gazebo_gps_plugin.h:54-60, 113, 129; src/gazebo_gps_plugin.cpp:309-312
    GPS_RATE, GPS_DELAY, GPS_TAU, GPS_EPH, GPS_EPV = 5.0, 0.12, 60.0, 1.0, 1.0
    GPS_NOISE = (2.0e-4, 2.0e-4, 4.0e-4)  # position noise density (m/sqrt(Hz)), north east up
    GPS_VNOISE = (0.2, 0.2, 0.4)  # velocity noise density ((m/s)/sqrt(Hz))
    GPS_WALK = (2.0, 2.0, 4.0)  # bias random walk ((m/s)/sqrt(Hz))
    # iris.sdf.jinja:441-446 (pubRate 50, drift 0); gazebo_barometer_plugin.cpp:182 (1 Pa RMS)
    BARO_RATE, BARO_NOISE_PA, BARO_DRIFT_PA_S = 50.0, 1.0, 0.0
    # iris.sdf.jinja:433-440 (= include/gazebo_magnetometer_plugin.h:68-73)
    MAG = dict(rate=100.0, density=0.0004, walk=6.4e-6, tau=600.0)

    def __init__(self, scale, seed):
        self.k = scale
        self.rng = random.Random(seed * 1000003 + 23)
        self.gyro_bias = [self.k * self.GYRO["turn_on"] * self.n() for _ in range(3)]
        self.accel_bias = [self.k * self.ACCEL["turn_on"] * self.n() for _ in range(3)]
        self.gps_bias = [0.0, 0.0, 0.0]
        self.gps_buffer = collections.deque()
        self.next_gps = 0
        self.last_baro = 0
        self.baro_drift = 0.0
        self.held_baro = None
        self.mag_bias = [0.0, 0.0, 0.0]
        self.last_mag = 0
        self.held_mag = None

    def n(self):
        return self.rng.gauss(0.0, 1.0)

    def imu(self, acc, gyro, dt):
        """gazebo_imu_plugin.cpp addNoise: b <- phi b + sigma_bd n, y = x + b + sigma_d n, gyro first."""
        out = []
        for x, b, p in ((gyro, self.gyro_bias, self.GYRO), (acc, self.accel_bias, self.ACCEL)):
            sd = self.k * p["density"] / math.sqrt(dt)
            sb = self.k * p["walk"]
            sbd = math.sqrt(-sb * sb * p["tau"] / 2.0 * (math.exp(-2.0 * dt / p["tau"]) - 1.0))
            phi = math.exp(-dt / p["tau"])
            y = []
            for i in range(3):
                b[i] = phi * b[i] + sbd * self.n()
                y.append(x[i] + b[i] + sd * self.n())
            out.append(tuple(y))
        gyro_m, acc_m = out
        return acc_m, gyro_m

    def gps(self, t_usec, pos, vel, dt):
        """Measure (north, east, up) every step; the fix to send when one is
        due: the oldest measured less than GPS_DELAY ago (gazebo_gps_plugin.cpp
        OnWorldUpdate / OnSensorUpdate). (t_measured_usec, pos, vel) or None."""
        sq = math.sqrt(dt)
        nu = [self.n() for _ in range(9)]
        for i in range(3):
            b = self.gps_bias[i]
            self.gps_bias[i] = b + self.k * self.GPS_WALK[i] * sq * nu[6 + i] * dt - b / self.GPS_TAU
        p = [pos[i] + self.k * self.GPS_NOISE[i] * sq * nu[i] * (-1 if i == 2 else 1) + self.gps_bias[i]
             for i in range(3)]
        v = [vel[i] + self.k * self.GPS_VNOISE[i] * sq * nu[3 + i] * (-1 if i == 2 else 1) for i in range(3)]
        self.gps_buffer.append((t_usec, p, v))
        if t_usec < self.next_gps:
            while len(self.gps_buffer) > 1000:
                self.gps_buffer.popleft()
            return None
        self.next_gps = t_usec + int(round(1e6 / self.GPS_RATE))
        delay = int(round(self.GPS_DELAY * 1e6))
        while self.gps_buffer and (t_usec - self.gps_buffer[0][0] >= delay or len(self.gps_buffer) > 1000):
            self.gps_buffer.popleft()
        return self.gps_buffer[0] if self.gps_buffer else None

    def eph_epv(self, dt):
        """The accuracy claimed (m): the plugin's 1 m, or the model's own 1-sigma error when larger."""
        phi = 1.0 - 1.0 / self.GPS_TAU
        sig = [self.k * math.sqrt(self.GPS_NOISE[i] ** 2 * dt + self.GPS_WALK[i] ** 2 * dt ** 3 / (1 - phi * phi))
               for i in (0, 2)]
        return max(self.GPS_EPH, sig[0]), max(self.GPS_EPV, sig[1])

    def mag(self, t_usec, field):
        """The field (gauss, body) when the magnetometer publishes (more than
        1/100 s since the last, strictly), through the IMU's Gauss-Markov
        model with that interval as dt (gazebo_magnetometer_plugin.cpp); else None."""
        p = self.MAG
        since = t_usec - self.last_mag
        if since <= 1e6 / p["rate"]:
            return None
        self.last_mag = t_usec
        dt = since * 1e-6
        sd = self.k * p["density"] / math.sqrt(dt)
        sb = self.k * p["walk"]
        sbd = math.sqrt(-sb * sb * p["tau"] / 2.0 * (math.exp(-2.0 * dt / p["tau"]) - 1.0))
        phi = math.exp(-dt / p["tau"])
        y = []
        for i in range(3):
            self.mag_bias[i] = phi * self.mag_bias[i] + sbd * self.n()
            y.append(field[i] + self.mag_bias[i] + sd * self.n())
        return tuple(y)

    def baro(self, t_usec, alt_amsl, p_hpa, g):
        """(abs_pressure hPa, pressure_alt m) when the barometer publishes
        (more than 1/50 s since the last, strictly), else None."""
        since = t_usec - self.last_baro
        if since <= 1e6 / self.BARO_RATE:
            return None
        self.last_baro = t_usec
        noise = self.k * self.BARO_NOISE_PA * self.n()
        self.baro_drift += self.k * self.BARO_DRIFT_PA_S * since * 1e-6
        err = noise + self.baro_drift
        t_local = 288.15 - 0.0065 * alt_amsl
        rho = 1.225 / (288.15 / t_local) ** 4.256
        return p_hpa + err * 0.01, alt_amsl - err / (g * rho)


class Writer:
    """The file-like pymavlink writes to: the current TCP connection."""

    def __init__(self):
        self.sock = None
        self.broken = False

    def write(self, buf):
        if self.sock is None or self.broken:
            return
        try:
            self.sock.sendall(buf)
        except OSError:
            self.broken = True


class Bridge:
    def __init__(self, args, quad):
        self.args = args
        self.quad = quad
        self.dt = 1.0 / args.rate
        self.rng = random.Random(args.seed)
        self.out = Writer()
        self.mav = mavlink.MAVLink(self.out, srcSystem=SYSID, srcComponent=COMPID)
        self.parser = None
        sensors = SensorModel(args.sensor_noise, args.seed) if args.sensor_noise > 0 else None
        self.msgs = Messages(args.home, not args.no_odometry, sensors)
        self.h = self.dt  # the last step's length (the IMU model's dt)
        self.t_usec = 0
        self.next_gps = 0
        self.last_hb = 0.0
        self.stop = False
        self.answered_usec = -1  # time_usec of the last HIL_ACTUATOR_CONTROLS applied
        self.lockstep = False  # waiting for each step's answer
        self.answered_here = False  # this connection has answered once
        self.csv = open(args.log_csv, "w") if args.log_csv else None
        if self.csv:
            self.csv.write(CSV_HEADER + "\n")
        self.warned_extra = False
        self.steps = 0

    # connection handling
    def accept(self, server):
        while not self.stop:
            r, _, _ = select.select([server], [], [], 0.2)
            if r:
                conn, addr = server.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                log(f"autopilot connected from {addr[0]}:{addr[1]}")
                self.out.sock, self.out.broken = conn, False
                self.parser = mavlink.MAVLink(None)
                self.parser.robust_parsing = True
                self.lockstep = self.args.no_freerun and not self.args.realtime
                self.answered_here = False
                self.warned_extra = False
                return conn
        return None

    def drop(self, conn, why):
        log(f"autopilot disconnected ({why}); physics frozen at t = {self.t_usec * 1e-6:.3f} s, listening again")
        try:
            conn.close()
        except OSError:
            pass
        self.out.sock = None

    def receive(self, conn, timeout):
        """Read what the autopilot sent within timeout; apply actuator
        controls. False when the connection is gone."""
        r, _, _ = select.select([conn], [], [], max(0.0, timeout))
        if not r:
            return True
        try:
            data = conn.recv(65536)
        except OSError:
            return False
        if not data:
            return False
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception as e:  # a garbled frame is skipped, never fatal
            log(f"parse error: {e}")
            msgs = []
        for msg in msgs:
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                self.apply(msg)
        return True

    def apply(self, msg):
        if msg.time_usec < self.answered_usec:
            return  # a late duplicate of an answer already applied
        armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        extra = self.quad.set_outputs(list(msg.controls), armed)
        if extra and not self.warned_extra:
            log(f"HIL_ACTUATOR_CONTROLS has {extra} non-zero output(s) past the model's "
                f"{self.quad.n_rotors} rotors: ignored")
            self.warned_extra = True
        self.answered_usec = msg.time_usec
        self.answered_here = True
        self.lockstep = self.lockstep or not self.args.realtime

    def heartbeat(self):
        now = time.time()
        if now - self.last_hb >= 1.0:
            self.mav.heartbeat_send(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                    mavlink.MAV_STATE_ACTIVE)
            self.last_hb = now

    def send_step(self):
        gps = self.t_usec >= self.next_gps
        if gps:
            self.next_gps += 100000
        self.msgs.step(self.mav, self.quad, self.t_usec, gps, self.h)

    def step_length(self):
        j = self.args.jitter
        return self.dt * (1.0 + self.rng.uniform(-j, j)) if j > 0 else self.dt

    def record(self):
        if self.csv:
            x = self.quad.state()
            f, mo = self.quad.command_fm()
            self.csv.write(f"{self.t_usec * 1e-6:.4f},{x[0]},{x[1]},{x[2]},{x[3]},{x[4]},{x[5]},{f},{mo},"
                           f"{int(self.quad.landed())}\n")

    def serve(self, conn):
        """Step while the autopilot is connected; True when it went away."""
        next_wall = time.time()
        while not self.stop:
            if self.args.duration > 0 and self.t_usec * 1e-6 >= self.args.duration - 1e-9:
                self.stop = True
                break
            self.heartbeat()
            self.send_step()
            if self.out.broken:
                self.drop(conn, "send failed")
                return True
            h = self.step_length()
            if self.lockstep:
                waited = resent = time.time()
                warned = False
                while self.answered_usec < self.t_usec and not self.stop:
                    if not self.receive(conn, 0.1):
                        self.drop(conn, "closed")
                        return True
                    self.heartbeat()
                    if not self.answered_here and time.time() - resent >= 0.1:
                        # --no-freerun: nothing heard yet on this link, say this step again
                        self.msgs.step(self.mav, self.quad, self.t_usec, False)
                        resent = time.time()
                    if not warned and time.time() - waited > 1.0:
                        log(f"lockstep: no HIL_ACTUATOR_CONTROLS for t = {self.t_usec} us after 1 s; waiting")
                        warned = True
            else:
                # wall-clock step (--realtime, or no answer yet on this connection)
                next_wall += h
                while not self.stop:
                    left = next_wall - time.time()
                    if not self.receive(conn, left):
                        self.drop(conn, "closed")
                        return True
                    if left <= 0 or (self.lockstep and self.answered_usec >= self.t_usec):
                        break
                if time.time() - next_wall > 1.0:
                    next_wall = time.time()  # fell behind (a stall): don't race to catch up
            self.record()
            self.quad.step(h)
            self.h = h
            self.t_usec += int(round(h * 1e6))
            self.steps += 1
        return False

    def run(self):
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind((self.args.host, self.args.port))
        server.listen(1)
        mode = "real time" if self.args.realtime else "lockstep"
        log(f"listening on tcp {self.args.host}:{self.args.port}, {mode}, {self.args.rate:g} Hz, "
            f"ground offset {self.quad.ground_offset * 1000:.3f} mm removed")
        try:
            while not self.stop:
                conn = self.accept(server)
                if conn is None:
                    break
                if not self.serve(conn):
                    conn.close()
                    break
        finally:
            server.close()
            if self.csv:
                self.csv.close()
        log(f"stopped at t = {self.t_usec * 1e-6:.3f} s after {self.steps} steps")
        return 0


def selftest(args):
    """Physics checks without an autopilot (the same as tests/python/test_mujoco.py)."""
    q = Quad(args.model, ct=args.ct)
    ok = True

    def check(name, cond, detail):
        nonlocal ok
        ok &= bool(cond)
        print(f"{'ok  ' if cond else 'FAIL'} {name}: {detail}")

    u_hover = q.mass * q.g / (2 * args.ct)
    q.reset(0, 1.0, 0)
    q.set_outputs([u_hover, u_hover])
    for _ in range(500):
        q.step(0.01)
    x = q.state()
    check("hover", abs(x[1] - 1.0) < 1e-6 and abs(x[0]) < 1e-9, f"u = {u_hover:.5f}, altitude after 5 s {x[1]:.9f} m")
    q.reset(0, 1.0, 0)
    q.set_thrusts([6.0, 6.0])
    for _ in range(100):
        q.step(0.01)
    x = q.state()
    want = 0.5 * (12.0 / q.mass - q.g) * 1.0
    check("climb", abs(x[1] - 1.0 - want) < 1e-6, f"rise in 1 s {x[1] - 1:.6f} m, (F/m - g) t^2/2 = {want:.6f}")
    q.reset(0, 1.0, 0)
    q.set_thrusts([4.0, 5.0])
    q.step(0.01)
    x = q.state()
    f, mo = q.command_fm()
    check("pitch", x[5] > 0 and abs(x[5] / 0.01 - mo / q.inertia) < 1e-6,
          f"back > front: M = {mo:.3f} N m, theta'' = {x[5] / 0.01:.4f} rad/s^2 (M/J = {mo / q.inertia:.4f})")
    q.reset(0, 0, 0)
    q.set_thrusts([0, 0])
    for _ in range(100):
        q.step(0.01)
    x = q.state()
    acc, gyro = q.imu()
    check("ground", abs(x[1]) < 1e-4 and abs(acc[2] + q.g) < 1e-3,
          f"altitude {x[1] * 1000:.4f} mm, zacc {acc[2]:.4f} m/s^2")
    tau = args.motor_tau or 0.05
    q = Quad(args.model, ct=args.ct, motor_tau=tau)
    q.reset(0, 1.0, 0)
    q.set_thrusts([10.0, 10.0])
    n = int(round(tau / 0.01))
    for _ in range(n):
        q.step(0.01)
    want = 10.0 * (1 - math.exp(-n * 0.01 / tau))
    check("lag", abs(q.actual[0] - want) < 1e-9, f"tau = {tau} s: thrust after {n * 0.01:.2f} s {q.actual[0]:.4f} N "
          f"(10 (1 - e^-t/tau) = {want:.4f})")
    return 0 if ok else 1


def parse_home(s):
    parts = [float(p) for p in s.split(",")]
    if len(parts) != 3 or not all(math.isfinite(p) for p in parts):
        raise argparse.ArgumentTypeError("expected LAT,LON,ALT")
    return tuple(parts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--instance", type=int, default=0, help="PX4 SITL instance: listen on 4560+I")
    ap.add_argument("--port", type=int, help="TCP port to listen on (default 4560+instance)")
    ap.add_argument("--host", default="127.0.0.1", help="address to listen on")
    ap.add_argument("--model", default=MODEL, help="MJCF file")
    ap.add_argument("--rate", type=float, default=100.0, help="steps per second (dt = 1/rate)")
    ap.add_argument("--jitter", type=float, default=0.0, help="each step's length off dt by up to +-F of it (uniform)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the jitter and of the sensor noise")
    ap.add_argument("--sensor-noise", type=float, default=0.0, metavar="SCALE",
                    help="PX4 gazebo-classic's sensor models on HIL_SENSOR and HIL_GPS, their noise, biases and "
                         "drift times SCALE (1: PX4's; HIL_GPS then at 5 Hz, 0.12 s late, the baro at 50 Hz); "
                         "0 (default): the exact values, HIL_GPS at 10 Hz")
    ap.add_argument("--realtime", action="store_true", help="step on the wall clock instead of lockstep")
    ap.add_argument("--no-freerun", action="store_true",
                    help="lockstep from the first step (as planar-sim: its messages resent every 0.1 s until "
                         "answered) instead of gazebo's wall-clock steps until the first answer")
    ap.add_argument("--no-odometry", action="store_true", help="don't send ODOMETRY")
    ap.add_argument("--home", type=parse_home, default=HOME, help="LAT,LON,ALT of the origin (default PX4 SITL's)")
    ap.add_argument("--ct", type=float, default=20.0, help="rotor thrust at full output (N), CA_ROTORn_CT")
    ap.add_argument("--thr-mdl-fac", type=float, default=0.0, help="THR_MDL_FAC f: rel = f u^2 + (1-f) u")
    ap.add_argument("--motor-tau", type=float, default=0.0, help="rotor thrust lag, first order (s); 0 = none")
    ap.add_argument("--lag-pieces", type=int, default=0,
                    help="with --motor-tau: hold the thrusts at their exact mean over N pieces of each step "
                         "(0: over each physics step; planar-sim's is ceil(dt/tau) in 1..4)")
    ap.add_argument("--drag", type=float, default=0.0, help="linear drag on north and up velocity (N s/m)")
    ap.add_argument("--x0", type=float, default=0.0)
    ap.add_argument("--y0", type=float, default=0.0, help="initial altitude (m)")
    ap.add_argument("--theta0", type=float, default=0.0)
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this much plant time (s); 0 = never")
    ap.add_argument("--log-csv", help="write t,x,y,theta,vx,vy,omega,F,M,landed per step (planar convention)")
    ap.add_argument("--selftest", action="store_true", help="check the physics without an autopilot and exit")
    args = ap.parse_args(argv)
    if args.port is None:
        args.port = 4560 + args.instance
    if not (1.0 <= args.rate <= 2000.0):
        ap.error("--rate must be in [1, 2000] Hz")
    if not (0.0 <= args.jitter < 1.0):
        ap.error("--jitter must be in [0, 1)")
    if not (0.0 <= args.thr_mdl_fac <= 1.0):
        ap.error("--thr-mdl-fac must be in [0, 1]")
    if not (args.ct > 0 and math.isfinite(args.ct)):
        ap.error("--ct must be > 0")
    if not (0.0 <= args.motor_tau <= 1.0):
        ap.error("--motor-tau must be in [0, 1] s")
    if not (0 <= args.lag_pieces <= 100):
        ap.error("--lag-pieces must be in 0..100")
    if not (args.drag >= 0.0):
        ap.error("--drag must be >= 0")
    if not (math.isfinite(args.sensor_noise) and args.sensor_noise >= 0.0):
        ap.error(f"--sensor-noise {args.sensor_noise}: expected a finite scale >= 0")
    try:
        import mujoco  # noqa: F401
    except ImportError:
        print("error: the mujoco Python package is not installed (pip install -r scripts/requirements.txt)",
              file=sys.stderr)
        return 2
    if args.selftest:
        return selftest(args)
    quad = Quad(args.model, ct=args.ct, thr_mdl_fac=args.thr_mdl_fac, motor_tau=args.motor_tau, drag=args.drag,
                x0=args.x0, y0=args.y0, theta0=args.theta0, lag_pieces=args.lag_pieces)
    bridge = Bridge(args, quad)

    def on_signal(signum, frame):
        bridge.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return bridge.run()


if __name__ == "__main__":
    sys.exit(main())
