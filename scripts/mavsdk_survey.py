#!/usr/bin/env python3
"""Every call of MAVSDK-Python 3.x's Action, Telemetry, Mission, MissionRaw,
Param, Offboard, Geofence and Info plugins, once each, against the daemon and
a lockstep planar-sim, in one flight; each outcome recorded.

    scripts/mavsdk_survey.py [--bin-dir DIR] [--json OUT] [--speed 4] [--timeout 10]

Starts `planar-sim --lockstep --speed 4` and `planar-offboard run --api
udpout:127.0.0.1:PORT` (as tests/python/test_mavsdk.py does), connects
MAVSDK (the wheel's mavsdk_server, `udpin://0.0.0.0:PORT`) and walks the
plugins in an order where each call means something: on the ground
(information, telemetry, parameters, settings, mission and fence uploads),
armed on the ground, in the air (takeoff, goto, orbit, hold, every offboard
setpoint kind, a Mission plan, a MissionRaw plan), then land, return and the
calls that end things (kill, terminate, reboot, shutdown). The call list is
taken from the installed package (`dir()` of each plugin class): a call the
walk does not make is reported as NOT CALLED and fails the run.

Each call gets `--timeout` seconds; its outcome is OK (the value, shortened),
the MAVSDK error (e.g. `ActionError COMMAND_DENIED`), NO ITEM (a subscription
that gave nothing within the timeout) or HANG (a call that did not return).
STATUSTEXTs that arrive while a call runs are kept with it, and where a
call's effect matters (offboard setpoints, goto) the vehicle's mode and
position afterwards are checked.

`expect` is what PX4 SITL answers to the same call through MAVSDK, or, for
what this planar vehicle cannot do (east motion, yaw, orbits), what PX4
answers to a request it cannot carry out; None where that is not certain.
Each row's verdict: ok, expected-error (the error PX4 gives too), differs,
hang, or unknown (an error where PX4's answer is not certain). Exit status
1 when a call hangs or was not called. docs/MAVSDK.md is the table of a run.
"""
import argparse
import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from importlib.metadata import version

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
from mavcommon import free_tcp_port, free_udp_port  # noqa: E402

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the 'mavsdk' name's rename notice
    from mavsdk import System  # noqa: E402
    from mavsdk import action as m_action  # noqa: E402
    from mavsdk import geofence as m_geofence  # noqa: E402
    from mavsdk import info as m_info  # noqa: E402
    from mavsdk import mission as m_mission  # noqa: E402
    from mavsdk import mission_raw as m_raw  # noqa: E402
    from mavsdk import offboard as m_offboard  # noqa: E402
    from mavsdk import param as m_param  # noqa: E402
    from mavsdk import telemetry as m_telemetry  # noqa: E402

PLUGINS = {
    "action": m_action.Action,
    "telemetry": m_telemetry.Telemetry,
    "mission": m_mission.Mission,
    "mission_raw": m_raw.MissionRaw,
    "param": m_param.Param,
    "offboard": m_offboard.Offboard,
    "geofence": m_geofence.Geofence,
    "info": m_info.Info,
}

SPEED = 4.0  # --speed, set in main
M_PER_DEG = 6_371_000.0 * math.pi / 180.0  # the daemon's equirectangular Geo
NAN = float("nan")


def plugin_calls():
    """{plugin: [call names]} from the installed package."""
    out = {}
    for name, cls in PLUGINS.items():
        out[name] = sorted(m for m in dir(cls) if not m.startswith("_") and callable(getattr(cls, m)))
    return out


def short(v, n=160):
    """A value as text: MAVSDK objects by their fields, lists by length and first item."""
    if isinstance(v, (list, tuple)):
        s = f"{len(v)} items" + (f", first: {short(v[0], n)}" if v else "")
    elif hasattr(v, "int_params") and hasattr(v, "float_params"):  # param.AllParams
        s = (f"{len(v.int_params)} int, {len(v.float_params)} float, {len(v.custom_params)} custom; "
             f"float: {', '.join(p.name for p in v.float_params[:6])}...")
    elif hasattr(v, "mission_items") and not hasattr(v, "geofence_items"):  # mission.MissionPlan
        s = f"MissionPlan: {len(v.mission_items)} items"
    elif hasattr(v, "geofence_items"):  # mission_raw.MissionImportData
        s = (f"{len(v.mission_items)} mission, {len(v.geofence_items)} fence, "
             f"{len(v.rally_items)} rally items")
    else:
        s = v if isinstance(v, str) else str(v)
    s = " ".join(s.split())
    return s if len(s) <= n else s[: n - 3] + "..."


def error_name(e):
    """`ActionError COMMAND_DENIED` from a MAVSDK plugin error; None if not one."""
    r = getattr(e, "_result", None)
    if r is not None and hasattr(r, "result"):
        return f"{type(e).__name__} {getattr(r.result, 'name', r.result)}", getattr(r, "result_str", "")
    return None


class State:
    """The latest telemetry, kept by background subscriptions."""

    def __init__(self):
        self.position = None
        self.pvn = None
        self.mode = None
        self.armed = None
        self.in_air = None


class Survey:
    def __init__(self, drone, timeout):
        self.d = drone
        self.timeout = timeout
        self.rows = []
        self.texts = []  # (monotonic t, severity, text)
        self.st = State()
        self.called = set()
        self.home = None
        self.tasks = []
        self.t0 = time.monotonic()

    # --- background -------------------------------------------------------
    def start_background(self):
        async def keep(gen_fn, attr):
            while True:
                try:
                    async for x in gen_fn():
                        setattr(self.st, attr, x)
                except asyncio.CancelledError:
                    raise
                except Exception:
                    await asyncio.sleep(0.2)

        async def texts():
            while True:
                try:
                    async for t in self.d.telemetry.status_text():
                        self.texts.append((time.monotonic(), getattr(t.type, "name", str(t.type)), t.text))
                except asyncio.CancelledError:
                    raise
                except Exception:
                    await asyncio.sleep(0.2)

        t = self.d.telemetry
        for fn, attr in [(t.position, "position"), (t.position_velocity_ned, "pvn"), (t.flight_mode, "mode"),
                         (t.armed, "armed"), (t.in_air, "in_air")]:
            self.tasks.append(asyncio.ensure_future(keep(fn, attr)))
        self.tasks.append(asyncio.ensure_future(texts()))

    async def stop_background(self):
        for t in self.tasks:
            t.cancel()
        await asyncio.gather(*self.tasks, return_exceptions=True)

    # --- geometry ---------------------------------------------------------
    def north(self):
        p = self.st.position
        return (p.latitude_deg - self.home.latitude_deg) * M_PER_DEG

    def east(self):
        p = self.st.position
        return (p.longitude_deg - self.home.longitude_deg) * M_PER_DEG * math.cos(math.radians(self.home.latitude_deg))

    def alt(self):
        return self.st.position.relative_altitude_m

    def lat_at(self, north_m):
        return self.home.latitude_deg + north_m / M_PER_DEG

    def lon_at(self, east_m):
        return self.home.longitude_deg + east_m / (M_PER_DEG * math.cos(math.radians(self.home.latitude_deg)))

    def where(self):
        p = self.st.position
        if p is None:
            return "no position"
        return (f"mode {getattr(self.st.mode, 'name', self.st.mode)}, armed {self.st.armed}, "
                f"N {self.north():.2f} E {self.east():.2f} alt {self.alt():.2f} m")

    async def wait(self, pred, timeout, what):
        """Poll `pred()` on the kept telemetry; False (and a note) on timeout."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                if pred():
                    return True
            except (AttributeError, TypeError):
                pass
            if time.monotonic() > deadline:
                self.note(f"waited {timeout:.0f} s for {what}: not reached ({self.where()})")
                return False
            await asyncio.sleep(0.05)

    def note(self, text):
        print(f"  note: {text}", flush=True)
        self.rows.append({"plugin": "-", "call": "note", "outcome": "NOTE", "value": text, "verdict": "note"})

    # --- one call ---------------------------------------------------------
    async def call(self, plugin, name, *args, variant=None, expect="OK", state="", observe=None, why="",
                   timeout=None, subscription=False, runner=None):
        """Call plugin.name(*args) once, recorded. `expect`: PX4's answer ("OK",
        a result name, a set of them, or None: not certain). `observe`: an
        async () -> (passed or None, text) run after a call that returned.
        `runner`: an async (fn) -> value that makes the call itself (streams
        read to their end)."""
        fn = getattr(getattr(self.d, plugin), name)
        self.called.add((plugin, name))
        label = f"{plugin}.{name}" + (f" [{variant}]" if variant else "")
        timeout = timeout or self.timeout
        mark = time.monotonic()
        t = time.monotonic()
        value, outcome, detail = None, None, ""
        try:
            if runner is not None:
                value = await asyncio.wait_for(runner(fn), timeout)
                outcome = "OK"
            elif subscription:
                gen = fn(*args)
                try:
                    value = await asyncio.wait_for(gen.__anext__(), timeout)
                    outcome = "OK"
                except asyncio.TimeoutError:
                    outcome = "NO ITEM"
                finally:
                    try:
                        await gen.aclose()
                    except Exception:
                        pass
            else:
                value = await asyncio.wait_for(fn(*args), timeout)
                outcome = "OK"
        except asyncio.TimeoutError:
            outcome = "HANG"
        except Exception as e:  # noqa: BLE001 - every outcome is recorded
            en = error_name(e)
            if en:
                outcome, detail = en
            else:
                outcome, detail = f"exception {type(e).__name__}", str(e)
        dt = time.monotonic() - t
        obs_pass, obs = None, ""
        if observe is not None and outcome not in ("HANG",):
            try:
                obs_pass, obs = await observe()
            except Exception as e:  # noqa: BLE001
                obs_pass, obs = False, f"observation failed: {e!r}"
        await asyncio.sleep(0.1)  # a STATUSTEXT sent with the answer may come just after it
        texts = []
        for (tt, sev, txt) in self.texts:
            if tt >= mark and txt not in texts:
                texts.append(txt)
        verdict = self.verdict(outcome, expect, obs_pass)
        row = {
            "plugin": plugin, "call": name, "variant": variant, "label": label, "state": state,
            "outcome": outcome, "result_str": detail, "value": short(value) if value is not None else None,
            "seconds": round(dt, 2), "expect": sorted(expect) if isinstance(expect, set) else expect,
            "observed": obs, "observed_ok": obs_pass, "statustext": [short(x, 90) for x in texts[:4]],
            "verdict": verdict, "why": why,
        }
        self.rows.append(row)
        shown = outcome if outcome != "OK" else f"OK {row['value'] or ''}"
        print(f"[{time.monotonic() - self.t0:6.1f}s] {label:58s} {verdict:15s} {short(shown, 90)}"
              + (f" | {obs}" if obs else "") + (f" | text: {'; '.join(row['statustext'])}" if texts else ""),
              flush=True)
        return value if outcome == "OK" else None

    @staticmethod
    def verdict(outcome, expect, obs_pass):
        if outcome == "HANG":
            return "hang"
        got = "OK" if outcome in ("OK",) else outcome.split(" ")[-1]
        if expect is None:
            if outcome == "OK" and obs_pass is not False:
                return "ok"
            return "unknown" if obs_pass is not False else "differs"
        want = expect if isinstance(expect, set) else {expect}
        if got in want or (outcome == "NO ITEM" and "NO ITEM" in want):
            if obs_pass is False:
                return "differs"
            return "ok" if got == "OK" else "expected-error"
        return "differs"


# --- the walk ---------------------------------------------------------------

# telemetry subscriptions with an item PX4 SITL sends (or MAVSDK makes up);
# (name, expect)
SUBSCRIPTIONS = [
    ("position", "OK"), ("home", "OK"), ("in_air", "OK"), ("landed_state", "OK"), ("armed", "OK"),
    ("vtol_state", "OK"), ("attitude_quaternion", "OK"), ("attitude_euler", "OK"),
    ("attitude_angular_velocity_body", "OK"), ("velocity_ned", "OK"), ("gps_info", "OK"), ("raw_gps", "OK"),
    ("battery", "OK"), ("flight_mode", "OK"), ("health", "OK"), ("rc_status", "OK"), ("status_text", None),
    ("actuator_control_target", None), ("actuator_output_status", None), ("odometry", "OK"),
    ("position_velocity_ned", "OK"), ("ground_truth", None), ("fixedwing_metrics", "OK"), ("imu", "OK"),
    ("scaled_imu", None), ("raw_imu", None), ("health_all_ok", "OK"), ("unix_epoch_time", "OK"),
    ("distance_sensor", None), ("scaled_pressure", None), ("heading", "OK"), ("altitude", "OK"),
    ("wind", None),
]

# set_rate_* and the rate asked (Hz): the daemon's own default rates, so the
# survey leaves the streams as they were
RATES = [
    ("set_rate_position", 10.0, "OK"), ("set_rate_home", 0.5, "OK"), ("set_rate_in_air", 1.0, "OK"),
    ("set_rate_landed_state", 1.0, "OK"), ("set_rate_vtol_state", 1.0, "OK"),
    ("set_rate_attitude_quaternion", 10.0, "OK"), ("set_rate_attitude_euler", 10.0, "OK"),
    ("set_rate_velocity_ned", 10.0, "OK"), ("set_rate_position_velocity_ned", 10.0, "OK"),
    ("set_rate_gps_info", 1.0, "OK"), ("set_rate_raw_gps", 1.0, "OK"), ("set_rate_health", 1.0, "OK"),
    ("set_rate_altitude", 1.0, "OK"), ("set_rate_imu", 1.0, "OK"), ("set_rate_scaled_imu", 1.0, "OK"),
    ("set_rate_raw_imu", 1.0, None), ("set_rate_fixedwing_metrics", 1.0, "OK"),
    ("set_rate_ground_truth", 1.0, "OK"), ("set_rate_battery", 1.0, "OK"), ("set_rate_rc_status", 1.0, "OK"),
    ("set_rate_actuator_control_target", 1.0, None), ("set_rate_actuator_output_status", 1.0, "OK"),
    ("set_rate_odometry", 1.0, "OK"), ("set_rate_distance_sensor", 1.0, "OK"),
    ("set_rate_unix_epoch_time", 1.0, "OK"),
]


def mission_item(lat, lon, alt, speed=NAN, loiter=NAN, yaw=NAN):
    MI = m_mission.MissionItem
    return MI(lat, lon, alt, speed, False, NAN, NAN, MI.CameraAction.NONE, loiter, NAN, 1.0, yaw, NAN,
              MI.VehicleAction.NONE)


def raw_item(seq, lat, lon, alt, mission_type=0, command=16, frame=6, p1=0.0, p2=0.5):
    return m_raw.MissionItem(seq, frame, command, 1 if seq == 0 else 0, 1, p1, p2, 0.0, NAN,
                             int(round(lat * 1e7)), int(round(lon * 1e7)), alt, mission_type)


async def walk(s, args):
    d = s.d
    # ---------------------------------------------------------------- connect
    async def connected():
        async for cs in d.core.connection_state():
            if cs.is_connected:
                return
    await asyncio.wait_for(connected(), 30)
    s.start_background()
    await s.wait(lambda: s.st.position is not None and s.st.mode is not None, 20, "first position")
    s.home = s.st.position
    print(f"connected; home {s.home.latitude_deg:.7f} {s.home.longitude_deg:.7f} "
          f"{s.home.absolute_altitude_m:.2f} m AMSL", flush=True)

    ground = "on the ground, disarmed"
    # ---------------------------------------------------------------- info
    for name in ["get_identification", "get_product", "get_version", "get_flight_information"]:
        await s.call("info", name, state=ground)
    await s.call("info", "flight_information", subscription=True, state=ground)

    # ---------------------------------------------------------------- telemetry
    async def sub(name, expect):
        await s.call("telemetry", name, subscription=True, expect=expect, state=ground)
    # status_text: the background collector holds it (row added at the end)
    await asyncio.gather(*(sub(n, e) for n, e in SUBSCRIPTIONS if n != "status_text"))
    await s.call("telemetry", "get_gps_global_origin", state=ground)
    for name, hz, expect in RATES:
        await s.call("telemetry", name, hz, expect=expect, state=ground)

    # ---------------------------------------------------------------- param
    await s.call("param", "select_component", 1, m_param.ProtocolVersion.V1, expect="UNKNOWN", state=ground,
                 why="MAVSDK 3.17 always returns UNKNOWN (the selection takes effect)")
    await s.call("param", "get_all_params", state=ground)
    await s.call("param", "get_param_float", "MPC_LAND_SPEED", state=ground)
    await s.call("param", "set_param_float", "MPC_LAND_SPEED", 0.7, state=ground)
    await s.call("param", "get_param_int", "NAV_DLL_ACT", state=ground,
                 why="an INT32 parameter in PX4")
    await s.call("param", "set_param_int", "NAV_DLL_ACT", 0, state=ground)
    await s.call("param", "get_param_custom", "MPC_LAND_SPEED", expect="TIMEOUT", state=ground,
                 why="custom (string) parameters are PARAM_EXT, which PX4's autopilot does not serve")
    await s.call("param", "set_param_custom", "MPC_LAND_SPEED", "0.7", expect="TIMEOUT", state=ground,
                 why="as get_param_custom")
    await s.call("param", "get_param_float", "NOT_A_PARAM", variant="unknown name", expect=None, state=ground)
    await s.call("param", "set_param_float", "MIS_TAKEOFF_ALT", 0.1, variant="out of range (0.5-1000)",
                 expect="OK", state=ground, why="PX4 does not range-check PARAM_SET")

    # ---------------------------------------------------------------- action settings, local answers
    await s.call("action", "get_takeoff_altitude", state=ground)
    await s.call("action", "set_takeoff_altitude", 3.0, state=ground)
    await s.call("action", "get_return_to_launch_altitude", state=ground)
    await s.call("action", "set_return_to_launch_altitude", 8.0, state=ground)
    await s.call("action", "set_current_speed", 3.0, state=ground)
    await s.call("action", "transition_to_fixedwing", expect="NO_VTOL_TRANSITION_SUPPORT", state=ground)
    await s.call("action", "transition_to_multicopter", expect="NO_VTOL_TRANSITION_SUPPORT", state=ground)
    await s.call("action", "set_actuator", 1, 0.0, expect=None, state=ground,
                 why="DO_SET_ACTUATOR; which PX4 module acknowledges it is not certain")
    await s.call("action", "set_relay", 1, m_action.RelayCommand.ON, expect=None, state=ground)
    await s.call("action", "set_gps_global_origin", s.home.latitude_deg, s.home.longitude_deg,
                 s.home.absolute_altitude_m, expect=None, state=ground,
                 why="SET_GPS_GLOBAL_ORIGIN, answered by GPS_GLOBAL_ORIGIN with the values set")

    # ---------------------------------------------------------------- geofence, rally (mission_raw too)
    h = s.home
    P = m_geofence.Point
    box = [P(s.lat_at(n), s.lon_at(e)) for n, e in [(-50, -50), (50, -50), (50, 50), (-50, 50)]]
    fence = m_geofence.GeofenceData([m_geofence.Polygon(box, m_geofence.FenceType.INCLUSION)],
                                    [m_geofence.Circle(P(h.latitude_deg, h.longitude_deg), 200.0,
                                                       m_geofence.FenceType.INCLUSION)])
    await s.call("geofence", "upload_geofence", fence, state=ground)
    await s.call("geofence", "download_geofence", state=ground)
    await s.call("geofence", "clear_geofence", state=ground)
    fence_items = [raw_item(i, s.lat_at(n), s.lon_at(e), 0.0, mission_type=1, command=5001, frame=5, p1=4.0)
                   for i, (n, e) in enumerate([(-50, -50), (50, -50), (50, 50), (-50, 50)])]
    await s.call("mission_raw", "upload_geofence", fence_items, state=ground)
    await s.call("mission_raw", "download_geofence", state=ground)
    rally = [raw_item(0, s.lat_at(20), h.longitude_deg, 5.0, mission_type=2, command=5100, p2=0.0)]
    await s.call("mission_raw", "upload_rally_points", rally, state=ground)
    await s.call("mission_raw", "download_rallypoints", state=ground)

    # ---------------------------------------------------------------- mission_raw: local imports
    plan = os.path.join(ROOT, "examples", "takeoff-waypoints-land.plan")
    wpl = os.path.join(ROOT, "examples", "square.waypoints")
    await s.call("mission_raw", "import_qgroundcontrol_mission", plan, state=ground)
    with open(plan) as f:
        await s.call("mission_raw", "import_qgroundcontrol_mission_from_string", f.read(), state=ground)
    await s.call("mission_raw", "import_mission_planner_mission", wpl, state=ground)
    with open(wpl) as f:
        await s.call("mission_raw", "import_mission_planner_mission_from_string", f.read(), state=ground)

    # ---------------------------------------------------------------- mission on the ground
    await s.call("mission", "get_return_to_launch_after_mission", state=ground)
    await s.call("mission", "set_return_to_launch_after_mission", False, state=ground)
    lon = h.longitude_deg
    items = [mission_item(s.lat_at(5), lon, 4.0, speed=3.0), mission_item(s.lat_at(15), lon, 6.0, speed=4.0),
             mission_item(s.lat_at(25), lon, 4.0), mission_item(s.lat_at(20), lon, 5.0)]
    mission_plan = m_mission.MissionPlan(items)

    async def settle():
        await asyncio.sleep(0.5)  # MAVSDK answers BUSY to a transfer right after the last one ended

    # cancels, each of a transfer in progress: 900 items on the plane (the limit is 1000)
    big = m_mission.MissionPlan([mission_item(s.lat_at(1.0 + k), lon, 5.0) for k in range(900)])
    big_raw = [raw_item(k, s.lat_at(1.0 + k), lon, 5.0) for k in range(900)]
    await s.call("mission", "upload_mission", big, variant="900 items", state=ground)

    async def cancel(plugin, name, transfer, what):
        """Start `transfer()`, and cancel it while it runs (a transfer that
        ended before the cancel is restarted, sooner)."""
        for delay in (0.02, 0.01, 0.005, 0.0, 0.0):
            await settle()
            task = asyncio.ensure_future(transfer())
            await asyncio.sleep(delay)
            if not task.done():
                break
            try:
                task.result()
            except Exception:  # noqa: BLE001
                pass

        async def ended():
            try:
                r = await asyncio.wait_for(task, 10)
                return False, f"the {what} was not cancelled: it returned {short(r, 60)}"
            except asyncio.TimeoutError:
                return False, f"the {what} did not end within 10 s"
            except Exception as e:  # noqa: BLE001
                en = error_name(e)
                name = en[0] if en else repr(e)
                return "CANCELLED" in name, f"the {what} ended {name}"

        await s.call(plugin, name, state=f"{ground}, {what} in progress", observe=ended)

    await cancel("mission", "cancel_mission_download", d.mission.download_mission, "900-item download")
    await cancel("mission_raw", "cancel_mission_download", d.mission_raw.download_mission, "900-item download")
    await cancel("mission", "cancel_mission_upload", lambda: d.mission.upload_mission(big), "900-item upload")
    await cancel("mission_raw", "cancel_mission_upload", lambda: d.mission_raw.upload_mission(big_raw),
                 "900-item upload")
    await settle()
    await s.call("mission", "upload_mission",
                 m_mission.MissionPlan([mission_item(s.lat_at(5), lon, 4.0, loiter=2.0)]),
                 variant="loiter_time_s (NAV_DELAY)", state=ground)
    await settle()
    await s.call("mission", "upload_mission",
                 m_mission.MissionPlan([mission_item(s.lat_at(5), lon, 4.0, yaw=90.0)]),
                 variant="yaw_deg 90", expect=None, state=ground)
    await settle()
    await s.call("mission", "upload_mission",
                 m_mission.MissionPlan([mission_item(s.lat_at(5), s.lon_at(10), 4.0)]),
                 variant="10 m east of the plane", expect="INVALID_ARGUMENT", state=ground,
                 why="a place this vehicle cannot reach: PX4 refuses an item it cannot fly (e.g. outside the "
                     "geofence) with a MISSION_ACK error, MAVSDK's INVALID_ARGUMENT")

    async def to_end(fn, *a):
        last, n = None, 0
        async for x in fn(*a):
            last, n = x, n + 1
            if getattr(x, "has_mission", False):
                break
        return f"{n} progress items, last: {short(last, 120)}"

    await settle()
    await s.call("mission", "upload_mission_with_progress", mission_plan, state=ground,
                 runner=lambda fn: to_end(fn, mission_plan))
    await settle()
    await s.call("mission", "upload_mission", mission_plan, state=ground)
    await settle()
    await s.call("mission", "download_mission", state=ground)
    await settle()
    await s.call("mission", "download_mission_with_progress", state=ground, runner=lambda fn: to_end(fn))
    await s.call("mission", "is_mission_finished", state=ground)
    await s.call("mission", "set_current_mission_item", 0, state=ground)
    await s.call("offboard", "is_active", state=ground)
    await s.call("offboard", "start", expect="NO_SETPOINT_SET", state=ground,
                 why="MAVSDK refuses locally before any setpoint")

    # ---------------------------------------------------------------- arm, takeoff
    async def armable():
        async for hh in d.telemetry.health():
            if hh.is_armable:
                return True
    try:
        await asyncio.wait_for(armable(), 15)
    except asyncio.TimeoutError:
        s.note("not armable within 15 s")

    async def until_true(fn):
        async for ok in fn():
            if ok:
                return ok

    await s.call("telemetry", "health_all_ok", variant="until True (as MAVSDK examples wait)", state=ground,
                 runner=until_true, why="MAVSDK: gyro, accel, mag calibration, local, global, home position ok")
    await s.call("info", "get_speed_factor", state=ground,
                 why="MAVSDK measures ATTITUDE time_boot_ms against its clock (the lockstep --speed); asked "
                     "after a minute of telemetry (right after the Info plugin starts: INFORMATION_NOT_RECEIVED_YET)")
    armed_ground = "armed on the ground"
    await s.call("action", "arm", state=ground)
    await s.call("action", "disarm", state=armed_ground)
    await s.call("action", "arm_force", state=ground,
                 why="MAVSDK 3.17 sends param1 0 with 21196: a forced disarm, not an arm")
    await s.wait(lambda: s.st.armed is False, 3, "disarmed")
    await s.call("action", "arm", variant="again", state=ground)
    await s.wait(lambda: s.st.armed, 5, "armed")
    await s.call("action", "takeoff", state=armed_ground)
    await s.wait(lambda: abs(s.alt() - 3.0) < 0.1, 30, "takeoff altitude 3 m")
    air = "in the air, hold"
    await s.call("action", "disarm", variant="in the air", expect="COMMAND_DENIED", state=air)

    # ---------------------------------------------------------------- action in the air
    await s.call("action", "set_current_speed", 4.0, variant="in the air", state=air)

    async def arrive(n, alt, what, timeout=30):
        ok = await s.wait(lambda: abs(s.north() - n) < 0.2 and abs(s.alt() - alt) < 0.2, timeout, what)
        return ok, f"{'reached' if ok else 'NOT reached'} {what}: {s.where()}"

    target_n, target_alt = 10.0, 5.0
    await s.call("action", "goto_location", s.lat_at(target_n), h.longitude_deg, h.absolute_altitude_m + target_alt,
                 NAN, state=air, observe=lambda: arrive(target_n, target_alt, "10 m north, 5 m up"))

    async def stays(what):
        await asyncio.sleep(2.0)
        moved = abs(s.north() - target_n) > 0.3 or abs(s.alt() - target_alt) > 0.3
        return not moved, f"{'moved' if moved else 'stayed'} ({what}): {s.where()}"

    await s.call("action", "goto_location", s.lat_at(target_n), s.lon_at(10.0), h.absolute_altitude_m + target_alt,
                 NAN, variant="10 m east (off the plane)", expect="COMMAND_DENIED", state=air,
                 observe=lambda: stays("east goto"))

    async def yaw_check():
        await asyncio.sleep(2.0)
        return None, f"{s.where()}; heading stays north"

    await s.call("action", "goto_location", s.lat_at(target_n), h.longitude_deg, h.absolute_altitude_m + target_alt,
                 90.0, variant="yaw 90 deg", expect=None, state=air, observe=yaw_check,
                 why="the vehicle cannot yaw; PX4 fixed-wing ignores DO_REPOSITION's yaw too")
    await s.call("action", "do_orbit", 5.0, 2.0, m_action.OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                 s.lat_at(target_n), h.longitude_deg, h.absolute_altitude_m + target_alt,
                 expect={"UNSUPPORTED", "COMMAND_DENIED"}, state=air, observe=lambda: stays("orbit"),
                 why="an orbit is a horizontal circle: impossible on the plane")
    await s.call("action", "hold", state=air)

    # ---------------------------------------------------------------- offboard in the air
    off = m_offboard
    await s.call("offboard", "is_active", variant="in the air, before", state=air)

    def ned():
        p = s.st.pvn.position
        return p.north_m, p.east_m, p.down_m

    async def to_hold():
        try:
            await asyncio.wait_for(d.offboard.stop(), 5)
        except Exception:
            try:
                await asyncio.wait_for(d.action.hold(), 5)
            except Exception:
                pass
        await s.wait(lambda: getattr(s.st.mode, "name", "") == "HOLD", 5, "HOLD")
        await asyncio.sleep(1.2)  # the previous stream's targets age out (> 1 s)

    async def setpoint(name, arg, variant, check, expect_obs=True, why="", start_expect="OK"):
        """The setter, then (0.6 s of stream later) start, then the check."""
        await to_hold()
        n0, e0, d0 = ned()
        a = arg(n0, e0, d0)
        await s.call("offboard", name, *(a if isinstance(a, tuple) else (a,)), variant=variant,
                     state="in the air, hold (stream starts)", why=why)
        await asyncio.sleep(0.6)

        async def observe():
            await asyncio.sleep(3.0)
            mode = getattr(s.st.mode, "name", "")
            passed, text = check(n0, e0, d0)
            if mode != "OFFBOARD":
                passed = False
            return passed, f"after 3 s: {text}; {s.where()}"

        await s.call("offboard", "start", variant=f"with {name}" + (f" {variant}" if variant else ""),
                     expect=start_expect, state="in the air, stream running", observe=observe)

    def north_by(dn, tol=0.3):
        def check(n0, e0, d0):
            nn, ee, dd = ned()
            ok = abs(nn - (n0 + dn)) < tol and abs(dd - d0) < tol
            return ok, f"north {nn - n0:+.2f} m (asked {dn:+.1f}), down {dd - d0:+.2f} m"
        return check

    await s.call("offboard", "start", variant="in the air, no setpoint", expect="NO_SETPOINT_SET", state=air)
    await setpoint("set_position_ned", lambda n, e, dn: off.PositionNedYaw(n + 3.0, 0.0, dn, 0.0), None,
                   north_by(3.0))
    await s.call("offboard", "is_active", variant="in OFFBOARD", state="in the air, offboard")

    def east_check(n0, e0, d0):
        nn, ee, dd = ned()
        return False, f"east {s.east():+.2f} m (asked +3.0 east; vehicle on the plane); north {nn - n0:+.2f}"

    await setpoint("set_position_ned", lambda n, e, dn: off.PositionNedYaw(n, 3.0, dn, 0.0),
                   "3 m east (off the plane)", east_check,
                   why="impossible: a refusal (STATUSTEXT, no OFFBOARD) is the answer; flying only N/D is not")

    def yaw_off_check(n0, e0, d0):
        return None, "yaw 90 deg asked; the vehicle cannot yaw"

    await setpoint("set_position_ned", lambda n, e, dn: off.PositionNedYaw(n, 0.0, dn, 90.0), "yaw 90 deg",
                   yaw_off_check)

    def east_vel_check(n0, e0, d0):
        nn, ee, dd = ned()
        return False, f"east {s.east():+.2f} m (asked 1 m/s east); north {nn - n0:+.2f}, down {dd - d0:+.2f} m"

    await setpoint("set_velocity_ned", lambda n, e, dn: off.VelocityNedYaw(0.0, 1.0, 0.0, 0.0), "1 m/s east",
                   east_vel_check, why="impossible, as the east position")

    def moving_north(n0, e0, d0):
        nn, ee, dd = ned()
        ok = (nn - n0) > 2.0 and abs(dd - d0) < 0.5
        return ok, f"north {nn - n0:+.2f} m at 1 m/s asked (3.6 s wall, ~{3.6 * SPEED:.0f} s plant), down {dd - d0:+.2f} m"

    await setpoint("set_velocity_ned", lambda n, e, dn: off.VelocityNedYaw(1.0, 0.0, 0.0, 0.0), None, moving_north)
    await setpoint("set_position_velocity_ned",
                   lambda n, e, dn: (off.PositionNedYaw(n + 2.0, 0.0, dn, 0.0), off.VelocityNedYaw(0.0, 0.0, 0.0, 0.0)),
                   None, north_by(2.0))
    await setpoint("set_position_velocity_acceleration_ned",
                   lambda n, e, dn: (off.PositionNedYaw(n + 2.0, 0.0, dn, 0.0), off.VelocityNedYaw(0.0, 0.0, 0.0, 0.0),
                                     off.AccelerationNed(0.0, 0.0, 0.0)),
                   None, north_by(2.0))

    def stays_check(n0, e0, d0):
        nn, ee, dd = ned()
        return None, f"north {nn - n0:+.2f} m, down {dd - d0:+.2f} m"

    await setpoint("set_acceleration_ned", lambda n, e, dn: off.AccelerationNed(0.0, 0.0, 0.0), "zero", stays_check)
    await setpoint("set_velocity_body", lambda n, e, dn: off.VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0), "1 m/s forward",
                   moving_north)
    # hover thrust of the default model: m g / F_max = 9.81 / 40
    hover = 9.80665 / 40.0
    await setpoint("set_attitude", lambda n, e, dn: off.Attitude(0.0, 0.0, 0.0, hover), "level, hover thrust",
                   stays_check, why="pitch and thrust are what this vehicle has")
    await setpoint("set_attitude", lambda n, e, dn: off.Attitude(10.0, 0.0, 0.0, hover), "roll 10 deg",
                   stays_check, why="impossible: the vehicle cannot roll; refused", start_expect="COMMAND_DENIED")
    await setpoint("set_attitude_rate", lambda n, e, dn: off.AttitudeRate(0.0, 0.0, 0.0, hover),
                   "zero rates, hover thrust", stays_check)
    await setpoint("set_actuator_control",
                   lambda n, e, dn: off.ActuatorControl([off.ActuatorControlGroup([NAN] * 8),
                                                         off.ActuatorControlGroup([NAN] * 8)]),
                   "all NaN (no change)", stays_check)

    def global_check(n0, e0, d0):
        nn, ee, dd = ned()
        ok = abs(nn - (n0 + 3.0)) < 0.3 and abs(dd - d0) < 0.3
        return ok, f"north {nn - n0:+.2f} m (asked +3.0), down {dd - d0:+.2f} m"

    await setpoint("set_position_global",
                   lambda n, e, dn: off.PositionGlobalYaw(s.lat_at(s.north() + 3.0), h.longitude_deg, s.alt(), 0.0,
                                                          off.PositionGlobalYaw.AltitudeType.REL_HOME),
                   "3 m north, REL_HOME", global_check)
    await to_hold()
    n0, e0, d0 = ned()
    await d.offboard.set_position_ned(off.PositionNedYaw(n0, 0.0, d0, 0.0))
    await asyncio.sleep(0.6)
    try:
        await asyncio.wait_for(d.offboard.start(), 5)
    except Exception as e:  # noqa: BLE001
        s.note(f"offboard start before stop: {e}")
    await s.wait(lambda: getattr(s.st.mode, "name", "") == "OFFBOARD", 3, "OFFBOARD before stop")

    async def held():
        ok = await s.wait(lambda: getattr(s.st.mode, "name", "") == "HOLD", 3, "HOLD after stop")
        return ok, s.where()

    await s.call("offboard", "stop", state="in the air, offboard", observe=held)
    await s.call("offboard", "is_active", variant="after stop", state=air)

    # ---------------------------------------------------------------- mission in the air
    await s.call("mission", "mission_progress", subscription=True, state=air)

    def mission_running(plugin="mission"):
        async def obs():
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                if getattr(s.st.mode, "name", "") == "MISSION":
                    return True, s.where()
                try:
                    if await asyncio.wait_for(getattr(d, plugin).is_mission_finished(), 2):
                        return True, f"flown to its end already: {s.where()}"
                except Exception:
                    pass
                await asyncio.sleep(0.1)
            return False, f"no MISSION mode within 5 s: {s.where()}"
        return obs

    await s.call("mission", "start_mission", state=air, observe=mission_running())
    # wait until the first item is reached, then pause
    await s.wait(lambda: abs(s.north() - 5.0) < 0.3 and abs(s.alt() - 4.0) < 0.3, 30, "mission item 0")
    await asyncio.sleep(0.5)

    async def paused():
        ok = await s.wait(lambda: getattr(s.st.mode, "name", "") == "HOLD", 5, "HOLD")
        return ok, s.where()

    await s.call("mission", "pause_mission", state="in the air, mission", observe=paused)
    await s.call("mission", "is_mission_finished", variant="paused", state="in the air, paused")
    await s.call("mission", "set_current_mission_item", 2, variant="item 2 while paused",
                 state="in the air, paused")
    await s.call("mission", "start_mission", variant="resume at item 2", state="in the air, paused",
                 observe=mission_running())

    async def finished(plugin, what):
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if await asyncio.wait_for(getattr(d, plugin).is_mission_finished(), 5):
                    return True
            except Exception:
                pass
            await asyncio.sleep(0.3)
        s.note(f"{what}: is_mission_finished never True ({s.where()})")
        return False

    t_m = time.monotonic()
    done = await finished("mission", "mission")
    await s.call("mission", "is_mission_finished", variant="at the end", state="in the air, mission flown",
                 observe=lambda: _const(done, f"True after {time.monotonic() - t_m:.1f} s; {s.where()}"))
    await s.call("mission", "clear_mission", state="in the air, hold")

    # ---------------------------------------------------------------- mission_raw in the air
    raw = [raw_item(0, s.lat_at(12.0), h.longitude_deg, 5.0), raw_item(1, s.lat_at(6.0), h.longitude_deg, 4.0)]
    changed = asyncio.ensure_future(s.call("mission_raw", "mission_changed", subscription=True, state=air,
                                            why="fires on a MISSION_ACK ACCEPTED (opaque_id 0) or a new "
                                                "MISSION_CURRENT.mission_id: subscribed across this upload",
                                            timeout=8))
    await asyncio.sleep(0.5)
    await s.call("mission_raw", "upload_mission", raw, state=air)
    await changed
    await s.call("mission_raw", "download_mission", state=air)
    await s.call("mission_raw", "set_current_mission_item", 0, state=air)
    await s.call("mission_raw", "mission_progress", subscription=True, state=air)
    await s.call("mission_raw", "start_mission", state=air, observe=mission_running("mission_raw"))
    await s.wait(lambda: abs(s.north() - 12.0) < 0.3, 30, "raw item 0")
    await s.call("mission_raw", "pause_mission", state="in the air, mission", observe=paused)
    await s.call("mission_raw", "is_mission_finished", state="in the air, paused")
    await s.call("mission_raw", "start_mission", variant="resume", state="in the air, paused",
                 observe=mission_running("mission_raw"))
    t_m = time.monotonic()
    done = await finished("mission_raw", "mission_raw")
    s.note(f"mission_raw plan finished: {done} ({time.monotonic() - t_m:.1f} s; {s.where()})")
    await s.call("mission_raw", "clear_mission", state="in the air, hold")

    # ---------------------------------------------------------------- land, return, kill, the ends
    alt0 = s.alt()

    async def descending():
        ok = await s.wait(lambda: s.alt() < alt0 - 0.5, 10, "descending")
        return ok, s.where()

    await s.call("action", "land", state=air, observe=descending)

    async def returned():
        ok = await s.wait(lambda: s.st.armed is False, 90, "landed at home and disarmed")
        return ok and abs(s.north()) < 0.3 and abs(s.alt()) < 0.1, f"disarmed: {s.where()}"

    await s.call("action", "return_to_launch", state="in the air, landing", observe=returned)
    await s.call("action", "arm", variant="for kill", state=ground)
    await s.wait(lambda: s.st.armed, 5, "armed")

    async def killed():
        ok = await s.wait(lambda: s.st.armed is False, 5, "disarmed by kill")
        return ok, s.where()

    await s.call("action", "kill", state=armed_ground, observe=killed)
    await s.call("action", "terminate", state=ground)
    await s.call("action", "reboot", state=ground)
    await s.call("action", "shutdown", state=ground)


async def _const(passed, text):
    return passed, text


async def run(args):
    mavsdk_port, plant = free_udp_port(), free_udp_port()
    logdir = tempfile.mkdtemp(prefix="mavsdk-survey-")
    procs = []

    def start(argv, name):
        log = open(os.path.join(logdir, f"{name}.log"), "w")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)
        procs.append((p, log))
        return p

    sim = os.path.join(args.bin_dir, "planar-sim")
    daemon = os.path.join(args.bin_dir, "planar-offboard")
    for b in (sim, daemon):
        if not os.path.exists(b):
            sys.exit(f"{b} not found (cargo build --release --bins, or --bin-dir)")
    start([sim, "--lockstep", "--speed", str(args.speed), "--link", f"udpin:127.0.0.1:{plant}"], "sim")
    start([daemon, "run", "--api", f"udpout:127.0.0.1:{mavsdk_port}", "--gcs", "udpin:127.0.0.1:0", "--plant", f"udpout:127.0.0.1:{plant}"],
          "daemon")
    drone = System(port=free_tcp_port())
    t0 = time.monotonic()
    s = Survey(drone, args.timeout)
    try:
        await drone.connect(system_address=f"udpin://0.0.0.0:{mavsdk_port}")
        await asyncio.wait_for(walk(s, args), args.max_minutes * 60)
    except asyncio.TimeoutError:
        s.note(f"the walk did not finish within {args.max_minutes} min")
    finally:
        await s.stop_background()
        for p, log in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
            log.close()
        try:
            drone._stop_mavsdk_server()
        except Exception:
            pass
    elapsed = time.monotonic() - t0
    first_text = s.texts[0] if s.texts else None
    s.rows.append({"plugin": "telemetry", "call": "status_text", "variant": None, "label": "telemetry.status_text",
                   "state": "whole run (background)", "outcome": "OK" if first_text else "NO ITEM",
                   "value": short(f"{first_text[1]}: {first_text[2]}") if first_text else None, "expect": "OK",
                   "verdict": "ok" if first_text else "differs", "statustext": [],
                   "observed": f"{len(s.texts)} texts in the run", "seconds": 0.0, "result_str": "",
                   "why": "", "observed_ok": None})
    s.called.add(("telemetry", "status_text"))

    calls = plugin_calls()
    missing = [f"{p}.{c}" for p, cs in calls.items() for c in cs if (p, c) not in s.called]
    for m in missing:
        s.rows.append({"plugin": m.split(".")[0], "call": m.split(".")[1], "label": m, "outcome": "NOT CALLED",
                       "verdict": "not-called"})
    rows = [r for r in s.rows if r.get("verdict") != "note"]
    counts = {}
    for r in rows:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    print(f"\n{len(rows)} rows ({sum(len(c) for c in calls.values())} calls in the installed plugins, "
          f"{len(missing)} not called) in {elapsed:.0f} s: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    for r in rows:
        if r["verdict"] in ("differs", "hang", "unknown", "not-called"):
            print(f"  {r['verdict']:10s} {r['label']}: {r['outcome']} {r.get('observed') or ''}")
    print(f"logs: {logdir}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"mavsdk": version("mavsdk"), "seconds": round(elapsed, 1),
                       "speed": args.speed, "counts": counts, "calls": calls, "rows": s.rows}, f, indent=1)
    return 1 if missing or counts.get("hang") else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default_bin = os.environ.get("PLANAR_BIN_DIR") or next(
        (d for d in (os.path.join(ROOT, "target", "release"), os.path.join(ROOT, "target", "debug"))
         if os.path.exists(os.path.join(d, "planar-offboard"))), os.path.join(ROOT, "target", "release"))
    ap.add_argument("--bin-dir", default=default_bin, help="where planar-sim and planar-offboard are")
    ap.add_argument("--json", help="write every row here")
    ap.add_argument("--speed", type=float, default=4.0, help="planar-sim --lockstep --speed (default 4)")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds each call may take (default 10)")
    ap.add_argument("--max-minutes", type=float, default=15.0, help="the whole walk's limit")
    args = ap.parse_args()
    global SPEED
    SPEED = args.speed
    sys.exit(asyncio.run(run(args)))


if __name__ == "__main__":
    main()
