"""ULog flight logs (docs/ULOG.md), read with pyulog (its Python API and its
CLI tools) against what the .tlog saw: positions, thrust and modes at the
same plant times, the parameters against PARAM_VALUE, a daemon killed
mid-air, a log directory that cannot be written, and scripts/plot_ulog.py."""
import glob
import math
import os
import signal
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from pyulog import ULog

import mavcommon
from conftest import ROOT, SCRIPTS, bin_path, gcs, wait_position

A = mavutil.mavlink
VENV_BIN = os.path.dirname(sys.executable)
NAN = float("nan")


def daemon(procs, gcs_port, plant_port, *extra, tlog=None):
    args = [bin_path("planar-offboard"), "run", "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--api", "off",
            "--plant", f"udpout:127.0.0.1:{plant_port}", *extra]
    if tlog:
        args += ["--tlog", tlog]
    return procs.start(args, "daemon")


def logs(d):
    return sorted(glob.glob(os.path.join(d, "*", "*.ulg")))


def wait_for(pred, timeout, what):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if pred():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out: {what}")


def take_off(m, height=3.0):
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    home = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
    assert home is not None
    assert mavcommon.command(m, A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, home.alt / 1000 + height) \
        == A.MAV_RESULT_ACCEPTED


def climb_to(m, height, timeout=30):
    deadline = time.time() + timeout
    while time.time() < deadline:
        p = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
        if p is not None and -p.z > height:
            return p
    raise AssertionError(f"did not climb above {height} m")


def wait_disarmed(m, timeout=60):
    deadline = time.time() + timeout
    while time.time() < deadline:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcSystem() == m.target_system and hb.type != A.MAV_TYPE_GCS \
                and not hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED:
            return
    raise AssertionError("not disarmed")


def params_of(m):
    """Every PARAM_VALUE of a PARAM_REQUEST_LIST, by name."""
    m.mav.param_request_list_send(m.target_system, m.target_component)
    got, total, deadline = {}, None, time.time() + 10
    while time.time() < deadline and (total is None or len(got) < total):
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if p is not None:
            total = p.param_count
            got[p.param_id] = mavcommon.param_value(p)
    assert total is not None and len(got) == total
    return got


def tlog_frames(path):
    log = mavutil.mavlink_connection(path, dialect="common")
    out = []
    while True:
        msg = log.recv_match()
        if msg is None:
            return out
        out.append(msg)


def tool(name, *args):
    r = subprocess.run([os.path.join(VENV_BIN, name), *args], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f"{name}: {r.stderr}"
    return r.stdout


def first_per_time(frames, kind, key):
    d = {}
    for f in frames:
        if f.get_type() == kind:
            d.setdefault(key(f), f)
    return d


def test_a_flight_from_arm_to_disarm_reads_back_as_the_tlog_saw_it(procs, ports, tmp_path):
    gcs_port, plant_port = ports
    log_dir, tlog = str(tmp_path / "logs"), str(tmp_path / "flight.tlog")
    d = daemon(procs, gcs_port, plant_port, "--log-dir", log_dir, tlog=tlog)
    procs.sim(plant_port)
    m = gcs(gcs_port)
    assert wait_position(m, 10) is not None
    time.sleep(0.5)
    assert logs(log_dir) == [], "no file before arming"
    take_off(m, 2.0)
    climb_to(m, 1.5)
    # a parameter changed in flight, and the parameters as PARAM_VALUE says them
    m.mav.param_set_send(m.target_system, m.target_component, b"MPC_XY_VEL_MAX", 4.5, A.MAV_PARAM_TYPE_REAL32)
    time.sleep(0.5)
    params = params_of(m)
    assert abs(params["MPC_XY_VEL_MAX"] - 4.5) < 1e-6
    assert mavcommon.command(m, A.MAV_CMD_NAV_LAND) == A.MAV_RESULT_ACCEPTED
    wait_disarmed(m)
    time.sleep(1.0)
    files = logs(log_dir)
    assert len(files) == 1, files
    name = os.path.relpath(files[0], log_dir)
    assert len(name) == len("YYYY-MM-DD/HH_MM_SS.ulg") and name[4] == "-" and name[13] == "_", name
    assert procs.stop(d) == 0

    u = ULog(files[0])
    topics = {x.name: x for x in u.data_list}
    for t in ("vehicle_local_position", "vehicle_global_position", "vehicle_attitude", "vehicle_angular_velocity",
              "trajectory_setpoint", "vehicle_attitude_setpoint", "vehicle_thrust_setpoint",
              "vehicle_torque_setpoint", "actuator_motors", "vehicle_status", "vehicle_land_detected",
              "geofence_result", "estimator_states", "estimator_innovations", "clf_qp_status", "clf_qp_estimator"):
        assert t in topics, t
    assert u.msg_info_dict["sys_name"] == "planar-offboard"
    assert u.msg_info_dict["time_ref_utc"] == 0
    assert "ver_sw" in u.msg_info_dict and "sys_uuid" in u.msg_info_dict
    assert u.dropouts == [], "no dropouts in a short flight"

    # the parameters at the start as the vehicle's PARAM_VALUEs (but the one
    # changed), the change logged, and the defaults
    assert set(u.initial_parameters) == set(params)
    for k, v in params.items():
        if k != "MPC_XY_VEL_MAX":
            assert math.isclose(u.initial_parameters[k], v, rel_tol=1e-6, abs_tol=1e-9), (k, u.initial_parameters[k], v)
    changed = [(name, value) for _, name, value in u.changed_parameters]
    assert ("MPC_XY_VEL_MAX", pytest.approx(4.5)) in changed
    assert set(u.get_default_parameters(0)) == set(params)

    # every STATUSTEXT of the flight as a logged string, with its level
    texts = [(msg.log_level_str(), msg.message) for msg in u.logged_messages]
    assert ("INFO", "Landed") in texts and ("INFO", "Disarmed") in texts, texts
    sent = {bytes(f.text, "utf-8").decode() if isinstance(f.text, str) else f.text
            for f in tlog_frames(tlog) if f.get_type() == "STATUSTEXT"}
    assert {t for _, t in texts} <= sent

    frames = tlog_frames(tlog)
    # positions: each logged sample is the ODOMETRY of its plant time
    odom = first_per_time(frames, "ODOMETRY", lambda f: f.time_usec)
    lp = topics["vehicle_local_position"].data
    assert len(lp["timestamp"]) > 20
    for i, t in enumerate(lp["timestamp"]):
        o = odom[int(t)]
        assert (lp["x"][i], lp["z"][i]) == (pytest.approx(o.x, abs=0), pytest.approx(o.z, abs=0)), t
    # thrust: each logged setpoint is the HIL_ACTUATOR_CONTROLS sent for that plant time
    hil = first_per_time(frames, "HIL_ACTUATOR_CONTROLS", lambda f: f.time_usec)
    ts = topics["vehicle_thrust_setpoint"].data
    thrusts = [-ts["xyz[2]"][i] for i in range(len(ts["timestamp"]))]
    for i, t in enumerate(ts["timestamp"]):
        assert thrusts[i] == hil[int(t)].controls[3], t
    assert max(thrusts) > 0.3, "the flight's thrust is in the log"
    # modes: the armed heartbeats' modes in order are among the log's
    nav = {(4 << 16) | (3 << 24): 4, 6 << 16: 14, (4 << 16) | (2 << 24): 17, (4 << 16) | (6 << 24): 18}
    hb = [nav[f.custom_mode] for f in frames if f.get_type() == "HEARTBEAT" and f.type == A.MAV_TYPE_QUADROTOR
          and f.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED]
    vs = topics["vehicle_status"].data
    logged = [int(n) for n, a in zip(vs["nav_state"], vs["arming_state"]) if a == 2]
    dedup = lambda xs: [x for i, x in enumerate(xs) if i == 0 or xs[i - 1] != x]  # noqa: E731
    it = iter(dedup(logged))
    assert all(any(x == y for y in it) for x in dedup(hb)), (dedup(hb), dedup(logged))
    assert 17 in logged and 18 in logged
    assert vs["arming_state"][-1] == 1, "the last status is the disarm"
    # the controller's own: V, its bound, rows, at the control rate
    cs = topics["clf_qp_status"].data
    steps = len(cs["timestamp"])
    assert steps >= 5 * len(lp["timestamp"]), "the controller at the control rate, positions at 10 Hz"
    assert max(cs["v_pos"]) > 0 and max(cs["solve_time_us"]) > 0

    # pyulog's command-line tools
    assert "vehicle_local_position" in tool("ulog_info", files[0])
    out = tmp_path / "csv"
    out.mkdir()
    tool("ulog2csv", "-o", str(out), files[0])
    assert any(p.name.endswith("clf_qp_status_0.csv") for p in out.iterdir())
    lines = dict(l.split(",", 1) for l in tool("ulog_params", files[0]).splitlines() if "," in l)
    assert math.isclose(float(lines["CLF_ETA1"]), params["CLF_ETA1"], rel_tol=1e-6)

    # scripts/plot_ulog.py draws the flight from the .ulg alone
    plots = tmp_path / "plots"
    r = subprocess.run([sys.executable, os.path.join(SCRIPTS, "plot_ulog.py"), files[0], "--out", str(plots)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    pngs = sorted(p.name for p in plots.iterdir())
    assert len(pngs) >= 1 and all(os.path.getsize(plots / p) > 10_000 for p in pngs), pngs


def test_a_daemon_killed_mid_air_leaves_a_log_pyulog_reads(procs, ports, tmp_path):
    gcs_port, plant_port = ports
    log_dir = str(tmp_path / "logs")
    d = daemon(procs, gcs_port, plant_port, "--log-dir", log_dir)
    procs.sim(plant_port)
    m = gcs(gcs_port)
    assert wait_position(m, 10) is not None
    take_off(m, 3.0)
    climb_to(m, 2.0)
    time.sleep(1.5)
    d.send_signal(signal.SIGKILL)
    d.wait(5)
    files = logs(log_dir)
    assert len(files) == 1
    u = ULog(files[0])
    lp = next(x for x in u.data_list if x.name == "vehicle_local_position").data
    # up to the last flush (every 0.5 s): in the air, over a second of flight
    assert -lp["z"][-1] > 1.5, lp["z"][-1]
    assert lp["timestamp"][-1] - lp["timestamp"][0] > 1_000_000
    assert "Armed" in [x.message for x in u.logged_messages]
    assert "vehicle_local_position" in tool("ulog_info", files[0])


def test_a_log_directory_that_cannot_be_written_stops_logging_not_flying(procs, ports, tmp_path):
    gcs_port, plant_port = ports
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("in the way\n")
    daemon(procs, gcs_port, plant_port, "--log-dir", str(not_a_dir))
    procs.sim(plant_port)
    m = gcs(gcs_port)
    assert wait_position(m, 10) is not None
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    said = []
    deadline = time.time() + 5
    while time.time() < deadline:
        st = m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
        if st is not None:
            said.append((st.severity, st.text))
    stopped = [s for s in said if s[1].startswith("Logging stopped")]
    assert len(stopped) == 1 and stopped[0][0] == A.MAV_SEVERITY_ERROR, said
    # the vehicle flies on
    home = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
    assert mavcommon.command(m, A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, home.alt / 1000 + 2.0) \
        == A.MAV_RESULT_ACCEPTED
    climb_to(m, 1.5)
    log = open(os.path.join(procs.tmp, "daemon.log")).read()
    assert log.count("logging stopped") == 1, log


def test_log_from_start_to_stop(procs, ports, tmp_path):
    gcs_port, plant_port = ports
    log_dir = str(tmp_path / "logs")
    d = daemon(procs, gcs_port, plant_port, "--log-dir", log_dir, "--log-from-start")
    procs.sim(plant_port)
    m = gcs(gcs_port)
    assert wait_position(m, 10) is not None
    time.sleep(1.0)
    assert procs.stop(d) == 0
    files = logs(log_dir)
    assert len(files) == 1
    u = ULog(files[0])
    vs = next(x for x in u.data_list if x.name == "vehicle_status").data
    assert set(vs["arming_state"]) == {1}, "never armed, logged all the same"
    lp = next(x for x in u.data_list if x.name == "vehicle_local_position").data
    assert len(lp["timestamp"]) >= 5
