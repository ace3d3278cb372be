"""scripts/soak.py, short: ~35 s of the random walk with a fixed seed (the full soak is 20 minutes)."""
import json
import os
import subprocess
import sys

from conftest import SCRIPTS, bin_path


def test_soak_short(tmp_path):
    bindir = os.path.dirname(bin_path("planar-offboard"))
    bin_path("planar-sim")
    out = tmp_path / "soak"
    r = subprocess.run([sys.executable, os.path.join(SCRIPTS, "soak.py"), "--minutes", "0.5", "--seed", "11",
                        "--min-commands", "12", "--bin-dir", bindir, "--out", str(out), "--json"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode in (0, 1), r.stdout + r.stderr
    summary = json.loads(r.stdout)
    f = summary["figures"]
    # the walk did what a soak is for
    assert f["commands_sent"] >= 10 and f["commands_acked"] >= 8, f
    assert f["arms"] >= 1 and f["link_drops"] >= 1 and f["plant_s_total"] > 60, f
    assert (out / "rss.png").exists() and (out / "actions.log").exists()
    # every check, "every command answered" included (ids the dialect lacks too)
    failed = {k: v["detail"] for k, v in summary["checks"].items() if not v["ok"]}
    assert not failed, failed
    assert r.returncode == 0


def test_soak_checkers_catch_what_they_are_for():
    """The proxy's checks on synthetic traffic: an arm nobody asked for, a command never
    answered, a PARAM_SET never answered are each caught; the ordinary cases are not."""
    import random
    import time

    import soak
    from soak import A, Proxy

    class NoLog:
        def write(self, what):
            pass

    p = Proxy(free_port(), 0.0, random.Random(1), NoLog())
    p.known_params = {"COM_DL_LOSS_T"}

    def frames(msg, src=(1, 1)):
        mav = A.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        return p._parse(msg.pack(mav))

    def up(msg, now):
        for m in frames(msg, (255, 190)):
            p._observe_up(m, now)

    def down(msg, now):
        for m in frames(msg):
            p._observe_down(m, now)

    def hb(armed):
        return A.MAVLink_heartbeat_message(A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_PX4,
                                           A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (128 if armed else 0), 0, 3, 3)

    def cmd(c, p1=0.0, target=(1, 1)):
        return A.MAVLink_command_long_message(target[0], target[1], c, 0, p1, 0, 0, 0, 0, 0, 0)

    def ack(c, result=0):
        return A.MAVLink_command_ack_message(c, result, 0, 0, 255, 190)

    t = time.time()
    down(hb(False), t)
    up(cmd(400, 1.0), t + 0.5)              # an arm request ...
    down(ack(400), t + 0.51)
    down(hb(True), t + 1.0)                 # ... and the vehicle arms: fine
    down(hb(False), t + 20.0)               # lands and disarms
    down(hb(True), t + 21.0)                # arms again without a request: caught
    assert p.arms == 2 and len(p.arm_violations) == 1, p.arm_violations
    up(cmd(400, 1.0), t + 30.0)             # a request just before a stale disarmed heartbeat still counts
    down(hb(False), t + 30.2)
    down(ack(400), t + 30.3)
    down(hb(True), t + 30.6)
    assert len(p.arm_violations) == 1
    up(cmd(400, float("nan")), t + 40.0)    # NaN is no arm request
    down(ack(400, 2), t + 40.01)
    down(hb(False), t + 45.0)
    down(hb(True), t + 46.0)
    assert len(p.arm_violations) == 2
    # a command that reached the daemon: answered, then one never answered
    up(cmd(520), t + 50.0)
    down(ack(520, 3), t + 50.01)
    up(cmd(9999), t + 51.0)
    up(cmd(soak.FOREIGN_CMD, target=(7, 1)), t + 51.0)  # not for us: no answer expected
    p._sweep(t + 51.0 + Proxy.ACK_TIMEOUT + 0.1)
    assert [c for _, c, _ in p.delivered_unanswered] == [9999] and p.foreign_delivered == 1
    assert not p.spurious_acks
    # PARAM_SET of a known name with no PARAM_VALUE
    up(A.MAVLink_param_set_message(1, 1, b"COM_DL_LOSS_T", 5.0, A.MAV_PARAM_TYPE_REAL32), t + 60.0)
    p._sweep(t + 60.0 + Proxy.ACK_TIMEOUT + 0.1)
    assert [n for _, n in p.param_unanswered] == ["COM_DL_LOSS_T"]
    p.gs.close()
    p.ds.close()


def free_port():
    from conftest import free_udp_port
    return free_udp_port()
