#!/usr/bin/env python3
"""Fly planar-offboard with MAVSDK-Python on its defaults, as a PX4 SITL:

    target/release/planar-sim --lockstep --speed 1 &
    target/release/planar-offboard run &
    .venv/bin/python examples/mavsdk_offboard.py

`System().connect()` with no address listens on udpin://0.0.0.0:14540,
where the daemon's API link (PX4's onboard link of instance 0) sends.
Takes off to 3 m, flies offboard 5 m north and back, lands and waits for
the disarm. `--instance N` connects to instance N's API link (14540+N)."""
import argparse
import asyncio

from mavsdk import System
from mavsdk.offboard import PositionNedYaw


async def until(gen, pred, timeout, what):
    async def wait():
        async for x in gen:
            if pred(x):
                return x
    try:
        return await asyncio.wait_for(wait(), timeout)
    except asyncio.TimeoutError:
        raise SystemExit(f"error: {what} not within {timeout:.0f} s") from None


async def main(args):
    drone = System(port=args.grpc_port)
    if args.instance == 0:
        await drone.connect()  # MAVSDK's default: udpin://0.0.0.0:14540
    else:
        await drone.connect(system_address=f"udpin://0.0.0.0:{14540 + args.instance}")
    await until(drone.core.connection_state(), lambda s: s.is_connected, 30, "a vehicle")
    print("connected")
    await until(drone.telemetry.health(), lambda h: h.is_armable and h.is_global_position_ok, 30, "armable")
    await drone.action.set_takeoff_altitude(3.0)
    await drone.action.arm()
    await drone.action.takeoff()
    await until(drone.telemetry.position(), lambda p: p.relative_altitude_m > 2.9, 30, "3 m up")
    print("took off")
    # offboard: a setpoint before start, as PX4 wants
    await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
    await drone.offboard.start()
    for north in (5.0, 0.0):
        await drone.offboard.set_position_ned(PositionNedYaw(north, 0.0, -3.0, 0.0))
        p = await until(drone.telemetry.position_velocity_ned(),
                        lambda pv: abs(pv.position.north_m - north) < 0.05 and abs(pv.position.down_m + 3.0) < 0.05
                        and abs(pv.velocity.north_m_s) < 0.05,
                        30, f"{north} m north")
        print(f"offboard: at {p.position.north_m:.2f} m north, {-p.position.down_m:.2f} m up")
    await drone.offboard.stop()
    await drone.action.land()
    await until(drone.telemetry.armed(), lambda a: not a, 60, "landed and disarmed")
    print("landed and disarmed")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--instance", type=int, default=0, help="the daemon's --instance (default 0)")
    ap.add_argument("--grpc-port", type=int, default=50051, help="mavsdk_server's own gRPC port")
    asyncio.run(main(ap.parse_args()))
