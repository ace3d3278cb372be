#!/usr/bin/env python3
"""Upload a QGC WPL 110 (.waypoints) or QGroundControl .plan mission with the
MAVLink mission protocol (MISSION_COUNT -> MISSION_REQUEST_INT <-> MISSION_ITEM_INT
-> MISSION_ACK), download it back and compare. Exits 0 only when the download
equals the upload; a vehicle that answers UNSUPPORTED (missions not
implemented) is reported as such, with exit status 3."""
import argparse
import sys

from mavcommon import Failure, connect, fail, mavutil, wait_vehicle
from mission_upload import download, read_items, scaled, upload

EXIT_UNSUPPORTED = 3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", help="QGC WPL 110 .waypoints or QGroundControl .plan")
    ap.add_argument("--connect", default="udpin:0.0.0.0:14540",
                    help="pymavlink address of the vehicle (default: the API link of instance 0, as PX4 SITL)")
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
