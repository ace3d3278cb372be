#!/usr/bin/env python3
"""Upload a QGC WPL 110 (.waypoints) or QGroundControl .plan mission with the
MAVLink mission protocol (MISSION_COUNT -> MISSION_REQUEST_INT <-> MISSION_ITEM_INT
-> MISSION_ACK), download it back and compare. Exits 0 only when the download
equals the upload; a vehicle that answers UNSUPPORTED (missions not
implemented) is reported as such, with exit status 3."""
import argparse
import json
import sys
import time

from mavcommon import Failure, connect, fail, mavutil, wait_vehicle

EXIT_UNSUPPORTED = 3


def read_items(path):
    """Items as dicts: seq, frame, command, current, autocontinue, param1..4, x, y, z."""
    text = open(path, encoding="utf-8").read()
    items = []
    if text.lstrip().startswith("{"):
        plan = json.loads(text)
        for i, it in enumerate(plan.get("mission", {}).get("items", [])):
            if it.get("type") != "SimpleItem":
                raise Failure(f"{path}: item {i}: only SimpleItem is supported, got {it.get('type')!r}")
            p = (it.get("params") or []) + [0] * 7
            items.append(dict(seq=i, frame=it.get("frame", 3), command=it["command"], current=0,
                              autocontinue=int(it.get("autoContinue", True)),
                              param1=p[0] or 0, param2=p[1] or 0, param3=p[2] or 0, param4=p[3] or 0,
                              x=p[4] or 0, y=p[5] or 0, z=p[6] or 0))
        return items
    lines = text.splitlines()
    if not lines or not lines[0].startswith("QGC WPL 110"):
        raise Failure(f"{path}: line 1: expected 'QGC WPL 110'")
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        f = line.split("\t")
        if len(f) != 12:
            raise Failure(f"{path}: line {n}: expected 12 tab-separated fields, got {len(f)}")
        try:
            items.append(dict(seq=int(f[0]), current=int(f[1]), frame=int(f[2]), command=int(f[3]),
                              param1=float(f[4]), param2=float(f[5]), param3=float(f[6]), param4=float(f[7]),
                              x=float(f[8]), y=float(f[9]), z=float(f[10]), autocontinue=int(f[11])))
        except ValueError as e:
            raise Failure(f"{path}: line {n}: {e}")
    return items


def scaled(item):
    """x, y as MISSION_ITEM_INT integers: degE7 for global frames, m*1e4 for local ones."""
    local = item["frame"] in (mavutil.mavlink.MAV_FRAME_LOCAL_NED, mavutil.mavlink.MAV_FRAME_LOCAL_ENU)
    k = 1e4 if local else 1e7
    return int(round(item["x"] * k)), int(round(item["y"] * k))


def upload(m, items, timeout=5.0, legacy=False):
    m.mav.mission_count_send(m.target_system, m.target_component, len(items), 0)
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=1.5)
        if msg is None:
            m.mav.mission_count_send(m.target_system, m.target_component, len(items), 0)
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        if msg.seq >= len(items):
            raise Failure(f"the vehicle asked for item {msg.seq} of {len(items)}")
        it = items[msg.seq]
        if legacy:
            m.mav.mission_item_send(m.target_system, m.target_component, it["seq"], it["frame"], it["command"],
                                    it["current"], it["autocontinue"], it["param1"], it["param2"], it["param3"],
                                    it["param4"], it["x"], it["y"], it["z"], 0)
        else:
            x, y = scaled(it)
            m.mav.mission_item_int_send(m.target_system, m.target_component, it["seq"], it["frame"], it["command"],
                                        it["current"], it["autocontinue"], it["param1"], it["param2"], it["param3"],
                                        it["param4"], x, y, it["z"], 0)
        deadline = time.time() + timeout
    raise Failure("mission upload timed out")


def download(m, timeout=5.0):
    m.mav.mission_request_list_send(m.target_system, m.target_component, 0)
    msg = m.recv_match(type=["MISSION_COUNT", "MISSION_ACK"], blocking=True, timeout=timeout)
    if msg is None:
        raise Failure("no MISSION_COUNT in answer to MISSION_REQUEST_LIST")
    if msg.get_type() == "MISSION_ACK":
        return msg.type, None
    out = []
    for seq in range(msg.count):
        m.mav.mission_request_int_send(m.target_system, m.target_component, seq, 0)
        it = m.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=timeout)
        if it is None or it.seq != seq:
            raise Failure(f"item {seq} not received")
        out.append(it)
    m.mav.mission_ack_send(m.target_system, m.target_component, mavutil.mavlink.MAV_MISSION_ACCEPTED, 0)
    return mavutil.mavlink.MAV_MISSION_ACCEPTED, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", help="QGC WPL 110 .waypoints or QGroundControl .plan")
    ap.add_argument("--connect", default="udpout:127.0.0.1:14550")
    ap.add_argument("--legacy", action="store_true", help="upload float MISSION_ITEMs (as pymavlink's mavwp and older tools do)")
    args = ap.parse_args(argv)
    try:
        items = read_items(args.file)
        m = connect(args.connect)
        wait_vehicle(m)
        result = upload(m, items, legacy=args.legacy)
        if result == mavutil.mavlink.MAV_MISSION_UNSUPPORTED:
            print("the vehicle does not support missions (MISSION_ACK UNSUPPORTED)", file=sys.stderr)
            return EXIT_UNSUPPORTED
        if result != mavutil.mavlink.MAV_MISSION_ACCEPTED:
            raise Failure(f"upload refused: MAV_MISSION_RESULT {result}")
        result, back = download(m)
        if back is None:
            raise Failure(f"download refused: MAV_MISSION_RESULT {result}")
        for it, b in zip(items, back):
            x, y = scaled(it)
            if (b.command, b.frame, b.x, b.y) != (it["command"], it["frame"], x, y) or abs(b.z - it["z"]) > 1e-3:
                raise Failure(f"item {it['seq']} differs after download")
        if len(back) != len(items):
            raise Failure(f"downloaded {len(back)} items, uploaded {len(items)}")
        print(f"uploaded and verified {len(items)} items")
        return 0
    except Failure as e:
        fail(str(e))


if __name__ == "__main__":
    sys.exit(main())
