"""The daemon and planar-sim, driven from pymavlink directly."""
import time

from pymavlink import mavutil

import mavcommon
import mission_upload
from conftest import gcs, wait_position

A = mavutil.mavlink


def count(m, msg_type, seconds):
    n = 0
    end = time.time() + seconds
    while time.time() < end:
        if m.recv_match(type=msg_type, blocking=True, timeout=0.05) is not None:
            n += 1
    return n


def test_arming_modes_intervals_and_unknown_commands(procs, ports, tmp_path):
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    m = gcs(gcs_port)
    # no plant yet: arming refused
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_DENIED
    procs.sim(plant_port)
    assert wait_position(m, 10) is not None
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    # every mode change is acknowledged; the heartbeat decodes as the mode
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 4, 3) == A.MAV_RESULT_ACCEPTED  # AUTO.LOITER
    for _ in range(10):
        mavcommon.position_target(m, 0.0, 2.0)
        time.sleep(0.05)
    m.set_mode("OFFBOARD")
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.command == A.MAV_CMD_DO_SET_MODE and ack.result == A.MAV_RESULT_ACCEPTED
    deadline = time.time() + 3
    while time.time() < deadline and m.flightmode != "OFFBOARD":
        mavcommon.position_target(m, 0.0, 2.0)
        m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
    assert m.flightmode == "OFFBOARD"
    assert m.motors_armed()
    # telemetry rate changed by SET_MESSAGE_INTERVAL, measured
    # (a UDP GCS link: PX4 SITL's, ATTITUDE at 50 Hz)
    before = count(m, "ATTITUDE", 2.0) / 2.0
    assert mavcommon.command(m, A.MAV_CMD_SET_MESSAGE_INTERVAL, A.MAVLINK_MSG_ID_ATTITUDE, 100_000) == A.MAV_RESULT_ACCEPTED
    after = count(m, "ATTITUDE", 2.0) / 2.0
    assert 40 <= before <= 55, before
    assert 7 <= after <= 13, after
    # unknown command
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_RELAY, 1) == A.MAV_RESULT_UNSUPPORTED
    # ids the common dialect does not have at all: UNSUPPORTED with the id they came with, as PX4 answers
    for cmd in (1, 5, 9999, 42424, 65535):
        assert mavcommon.command(m, cmd, 1) == A.MAV_RESULT_UNSUPPORTED, cmd
    m.mav.command_int_send(1, 1, 0, 12345, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.command == 12345 and ack.result == A.MAV_RESULT_UNSUPPORTED, ack
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 4, 6) == A.MAV_RESULT_ACCEPTED  # AUTO.LAND


def test_tlog_reads_back_in_order(procs, ports, tmp_path):
    gcs_port, plant_port = ports
    tlog = str(tmp_path / "flight.tlog")
    d = procs.daemon(gcs_port, plant_port, tlog=tlog)
    procs.sim(plant_port)
    m = gcs(gcs_port)
    assert wait_position(m, 10) is not None
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    time.sleep(0.5)
    assert procs.stop(d) == 0, "SIGINT: exit status 0"
    log = mavutil.mavlink_connection(tlog, dialect="common")
    seen, last_t = [], 0.0
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        assert msg._timestamp >= last_t - 1e-6, "timestamps in order"
        last_t = msg._timestamp
        seen.append(msg)
    types = [x.get_type() for x in seen]
    for t in ("HEARTBEAT", "ODOMETRY", "HIL_ACTUATOR_CONTROLS", "COMMAND_LONG", "COMMAND_ACK", "LOCAL_POSITION_NED"):
        assert t in types, t
    arm = next(i for i, x in enumerate(seen) if x.get_type() == "COMMAND_LONG" and x.command == A.MAV_CMD_COMPONENT_ARM_DISARM)
    ack = next(i for i, x in enumerate(seen) if x.get_type() == "COMMAND_ACK" and x.command == A.MAV_CMD_COMPONENT_ARM_DISARM)
    assert arm < ack
    # the last frame is the zero-thrust setpoint of the shutdown
    last_sp = [x for x in seen if x.get_type() == "HIL_ACTUATOR_CONTROLS"][-1]
    assert last_sp.controls[3] == 0.0


def test_mission_clear_and_set_current(procs, ports):
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    m = gcs(gcs_port)
    # upload two items with MISSION_ITEM_INT
    m.mav.mission_count_send(m.target_system, m.target_component, 2, 0)
    for _ in range(2):
        req = m.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=3)
        assert req is not None
        mission_upload.send_item(m, mission_upload.item(req.seq, A.MAV_CMD_NAV_WAYPOINT, x=req.seq * 5.0, z=-5.0))
    ack = m.recv_match(type="MISSION_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.type == A.MAV_MISSION_ACCEPTED
    # set current: the command and MISSION_CURRENT
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == A.MAV_RESULT_ACCEPTED
    cur = m.recv_match(type="MISSION_CURRENT", blocking=True, timeout=3)
    while cur is not None and cur.seq != 1:
        cur = m.recv_match(type="MISSION_CURRENT", blocking=True, timeout=3)
    assert cur is not None and cur.total == 2
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MISSION_CURRENT, 7) == A.MAV_RESULT_DENIED
    # clear
    m.mav.mission_clear_all_send(m.target_system, m.target_component, 0)
    ack = m.recv_match(type="MISSION_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.type == A.MAV_MISSION_ACCEPTED
    m.mav.mission_request_list_send(m.target_system, m.target_component, 0)
    cnt = m.recv_match(type="MISSION_COUNT", blocking=True, timeout=3)
    assert cnt is not None and cnt.count == 0
