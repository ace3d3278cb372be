"""MAVSDK-Python 3.x (the wheel's own mavsdk_server), unmodified, against the
daemon and a lockstep planar-sim, as against PX4 SITL: telemetry.position(),
health() (armable, positions ok), in_air(), gps_info(),
the takeoff altitude parameter, takeoff, goto_location, return_to_launch
(climb, home, land, disarm)."""
import asyncio
import math
import warnings

import pytest

from conftest import bin_path, free_udp_port

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the 'mavsdk' name's rename notice
    from mavsdk import System


async def first(gen, timeout=10.0):
    async def one():
        async for x in gen:
            return x
    return await asyncio.wait_for(one(), timeout)


async def until(gen, pred, timeout):
    async def wait():
        async for x in gen:
            if pred(x):
                return x
    return await asyncio.wait_for(wait(), timeout)


def test_mavsdk_position_takeoff_goto_and_return(procs):
    mavsdk_port, plant = free_udp_port(), free_udp_port()
    procs.start([bin_path("planar-sim"), "--lockstep", "--speed", "4", "--link", f"udpin:127.0.0.1:{plant}"], "sim")
    procs.start([bin_path("planar-offboard"), "run", "--gcs", f"udpout:127.0.0.1:{mavsdk_port}",
                 "--plant", f"udpout:127.0.0.1:{plant}"], "daemon")

    async def fly():
        drone = System(port=free_udp_port())  # mavsdk_server's own gRPC port
        await drone.connect(system_address=f"udpin://0.0.0.0:{mavsdk_port}")
        await until(drone.core.connection_state(), lambda s: s.is_connected, 30)
        home = await first(drone.telemetry.position())
        assert abs(home.relative_altitude_m) < 0.05 and math.isfinite(home.latitude_deg)
        # the health MAVSDK's examples wait for before arming (SYS_STATUS bits, HOME_POSITION)
        h = await until(drone.telemetry.health(),
                        lambda h: h.is_armable and h.is_global_position_ok and h.is_home_position_ok, 15)
        assert h.is_local_position_ok and h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
        assert not await first(drone.telemetry.in_air()), "on the ground before takeoff"
        gps = await first(drone.telemetry.gps_info())
        assert str(gps.fix_type) == "FIX_3D", gps
        await drone.action.set_takeoff_altitude(3.0)
        assert abs(await drone.action.get_takeoff_altitude() - 3.0) < 1e-6
        # the enumerations are INT32 parameters, as PX4's (get/set_param_int)
        assert await drone.param.get_param_int("GF_ACTION") == 2
        await drone.param.set_param_int("NAV_DLL_ACT", 1)
        assert await drone.param.get_param_int("NAV_DLL_ACT") == 1
        await drone.param.set_param_int("NAV_DLL_ACT", 0)
        assert abs(await drone.param.get_param_float("MPC_XY_VEL_MAX") - 12.0) < 1e-6
        ints = {p.name for p in (await drone.param.get_all_params()).int_params}
        assert {"GF_ACTION", "NAV_DLL_ACT", "COM_DLL_EXCEPT", "COM_OBL_RC_ACT"} <= ints, ints
        await drone.action.arm()
        await drone.action.takeoff()
        await until(drone.telemetry.position(), lambda p: abs(p.relative_altitude_m - 3.0) < 0.1, 30)
        assert await first(drone.telemetry.in_air()), "in the air at the takeoff altitude"
        # 10 m north (the plane's heading), 2 m higher, in AMSL as MAVSDK sends it
        lat = home.latitude_deg + 10.0 / 111_195.0
        await drone.action.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + 5.0, float("nan"))
        p = await until(drone.telemetry.position(),
                        lambda p: abs(p.latitude_deg - lat) < 2e-7 and abs(p.relative_altitude_m - 5.0) < 0.1, 30)
        assert abs(p.longitude_deg - home.longitude_deg) < 1e-7
        await drone.action.return_to_launch()
        await until(drone.telemetry.armed(), lambda a: not a, 60)
        end = await first(drone.telemetry.position())
        assert abs(end.latitude_deg - home.latitude_deg) < 3e-6, "landed at home (within 0.3 m)"
        assert abs(end.relative_altitude_m) < 0.1
        assert not await until(drone.telemetry.in_air(), lambda a: not a, 5)

    asyncio.run(asyncio.wait_for(fly(), 150))
