"""The MAVLink mission protocol from the ground-station side, shared by
scripts/upload_mission.py and tests/python: mission files (QGC WPL 110,
QGroundControl .plan) as items, MISSION_COUNT -> MISSION_REQUEST_INT <->
MISSION_ITEM_INT -> MISSION_ACK uploads, MISSION_REQUEST_LIST downloads.

An item is a dict: seq, frame, command, current, autocontinue, param1..4,
x, y, z, with x and y in metres for local frames and in degrees for global
ones (scaled() gives the MISSION_ITEM_INT integers)."""
import json
import math
import time

from mavcommon import Failure, mavutil

A = mavutil.mavlink

# Seconds without a word from the vehicle after which an upload sends
# MISSION_COUNT again (the vehicle went idle: start again).
RESTART_AFTER = 1.5


def item(seq, command, x=0.0, y=0.0, z=0.0, frame=A.MAV_FRAME_LOCAL_NED,
         param1=0.0, param2=0.0, param3=0.0, param4=0.0, current=0, autocontinue=1):
    return dict(seq=seq, frame=frame, command=command, current=current, autocontinue=autocontinue,
                param1=param1, param2=param2, param3=param3, param4=param4, x=x, y=y, z=z)


def read_items(path):
    """The items of a QGC WPL 110 (.waypoints) or QGroundControl .plan file;
    Failure (naming the file and the line or item) when it is not one."""
    text = open(path, encoding="utf-8").read()
    items = []
    if text.lstrip().startswith("{"):
        plan = json.loads(text)
        for i, it in enumerate(plan.get("mission", {}).get("items", [])):
            if it.get("type") != "SimpleItem":
                raise Failure(f"{path}: item {i}: only SimpleItem is supported, got {it.get('type')!r}")
            p = (it.get("params") or []) + [0] * 7
            items.append(item(i, it["command"], frame=it.get("frame", 3), current=0,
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
            items.append(item(int(f[0]), int(f[3]), current=int(f[1]), frame=int(f[2]),
                              param1=float(f[4]), param2=float(f[5]), param3=float(f[6]), param4=float(f[7]),
                              x=float(f[8]), y=float(f[9]), z=float(f[10]), autocontinue=int(f[11])))
        except ValueError as e:
            raise Failure(f"{path}: line {n}: {e}")
    return items


def scaled(it):
    """x, y as MISSION_ITEM_INT integers: degE7 for global frames, m*1e4 for local ones."""
    local = it["frame"] in (A.MAV_FRAME_LOCAL_NED, A.MAV_FRAME_LOCAL_ENU)
    k = 1e4 if local else 1e7
    return int(round(it["x"] * k)), int(round(it["y"] * k))


def send_item(m, it, legacy=False):
    """One item as MISSION_ITEM_INT, or as a float MISSION_ITEM with legacy."""
    if legacy:
        m.mav.mission_item_send(m.target_system, m.target_component, it["seq"], it["frame"], it["command"],
                                it["current"], it["autocontinue"], it["param1"], it["param2"], it["param3"],
                                it["param4"], it["x"], it["y"], it["z"], 0)
    else:
        x, y = scaled(it)
        m.mav.mission_item_int_send(m.target_system, m.target_component, it["seq"], it["frame"], it["command"],
                                    it["current"], it["autocontinue"], it["param1"], it["param2"], it["param3"],
                                    it["param4"], x, y, it["z"], 0)


def upload(m, items, timeout=5.0, legacy=False, total=None, restart_after=RESTART_AFTER, restart_cancelled=False):
    """Send MISSION_COUNT and answer every MISSION_REQUEST_INT / MISSION_REQUEST
    with the item asked for until the vehicle's MISSION_ACK; returns its
    MAV_MISSION_RESULT.

    timeout: seconds the vehicle may go without asking for an item; total: if
    given, seconds the whole upload may take; restart_after: seconds of
    silence after which MISSION_COUNT is sent again (None: never);
    restart_cancelled: an OPERATION_CANCELLED ack (the vehicle gave up waiting
    for an item) starts the upload again instead of being returned.
    Failure on a timeout or a request for an item that is not there."""
    def start():
        m.mav.mission_count_send(m.target_system, m.target_component, len(items), 0)

    start()
    asked = heard = time.time()
    end = math.inf if total is None else asked + total
    while True:
        now = time.time()
        give_up = min(asked + timeout, end)
        if now >= give_up:
            raise Failure("mission upload timed out")
        wake = give_up if restart_after is None else min(give_up, heard + restart_after)
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                           timeout=max(wake - now, 0.01))
        if msg is None:
            if restart_after is not None and time.time() - heard >= restart_after:
                start()
                heard = time.time()
            continue
        heard = time.time()
        if msg.get_type() == "MISSION_ACK":
            if restart_cancelled and msg.type == A.MAV_MISSION_OPERATION_CANCELLED:
                start()
                continue
            return msg.type
        if msg.seq >= len(items):
            raise Failure(f"the vehicle asked for item {msg.seq} of {len(items)}")
        send_item(m, items[msg.seq], legacy)
        asked = time.time()


def download(m, timeout=5.0, resend=None):
    """MISSION_REQUEST_LIST, then MISSION_REQUEST_INT for each item, then the
    final MISSION_ACK: returns (MAV_MISSION_RESULT, MISSION_ITEM_INT messages
    in order), the messages None when the vehicle refused with a MISSION_ACK.

    Without resend every answer must come within timeout seconds, in order (a
    lost message is a Failure). With resend (seconds) an unanswered request is
    sent again after that long, items may come in any order, and timeout
    bounds the whole download (lossy links)."""
    end = time.time() + timeout

    def wait():
        return timeout if resend is None else max(min(resend, end - time.time()), 0.01)

    def retry():
        return resend is not None and time.time() < end

    count = None
    while count is None:
        m.mav.mission_request_list_send(m.target_system, m.target_component, 0)
        msg = m.recv_match(type=["MISSION_COUNT", "MISSION_ACK"], blocking=True, timeout=wait())
        if msg is not None and msg.get_type() == "MISSION_ACK":
            return msg.type, None
        if msg is not None:
            count = msg.count
        elif not retry():
            raise Failure("no MISSION_COUNT in answer to MISSION_REQUEST_LIST")
    got = {}
    while len(got) < count:
        seq = next(s for s in range(count) if s not in got)
        m.mav.mission_request_int_send(m.target_system, m.target_component, seq, 0)
        it = m.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=wait())
        if it is not None and it.seq < count and (it.seq == seq or resend is not None):
            got[it.seq] = it
        elif not retry():
            raise Failure(f"item {seq} not received")
    m.mav.mission_ack_send(m.target_system, m.target_component, A.MAV_MISSION_ACCEPTED, 0)
    return A.MAV_MISSION_ACCEPTED, [got[s] for s in range(count)]
