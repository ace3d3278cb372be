"""MAVSDK-Python 3.x (the wheel's own mavsdk_server), unmodified, against the
daemon and a lockstep planar-sim, as against PX4 SITL: telemetry.position(),
health() (armable, positions ok), in_air(), gps_info(),
the takeoff altitude parameter, takeoff, goto_location, return_to_launch
(climb, home, land, disarm)."""
import asyncio
import time
import math
import warnings

import pytest

from conftest import bin_path, free_udp_port
from mavcommon import free_tcp_port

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
    procs.start([bin_path("planar-offboard"), "run", "--api", f"udpout:127.0.0.1:{mavsdk_port}", "--gcs", "udpin:127.0.0.1:0",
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


def test_mavsdk_health_telemetry_mission_offboard_and_terminate(procs):
    """The calls PX4 answers that the daemon used to refuse or leave
    unanswered: health_all_ok, the altitude / fixed-wing metrics / UNIX time
    streams, the GPS global origin, flight information, a mission with a
    loiter time (NAV_DELAY) flown through its waypoints, offboard
    acceleration and global-position setpoints, terminate and reboot."""
    from mavsdk import mission as m_mission, offboard as m_off
    nan = float("nan")
    mavsdk_port, plant = free_udp_port(), free_udp_port()
    procs.start([bin_path("planar-sim"), "--lockstep", "--speed", "4", "--link", f"udpin:127.0.0.1:{plant}"], "sim")
    procs.start([bin_path("planar-offboard"), "run", "--api", f"udpout:127.0.0.1:{mavsdk_port}", "--gcs", "udpin:127.0.0.1:0",
                 "--plant", f"udpout:127.0.0.1:{plant}"], "daemon")

    async def fly():
        drone = System(port=free_udp_port())
        await drone.connect(system_address=f"udpin://0.0.0.0:{mavsdk_port}")
        await until(drone.core.connection_state(), lambda s: s.is_connected, 30)
        # as MAVSDK's examples wait before arming
        assert await until(drone.telemetry.health_all_ok(), lambda ok: ok, 15)
        home = await first(drone.telemetry.position())
        origin = await drone.telemetry.get_gps_global_origin()
        assert abs(origin.latitude_deg - home.latitude_deg) < 1e-6 and abs(origin.altitude_m - home.absolute_altitude_m) < 0.05
        alt = await first(drone.telemetry.altitude())
        assert abs(alt.altitude_amsl_m - home.absolute_altitude_m) < 0.05 and abs(alt.altitude_relative_m) < 0.05
        hud = await first(drone.telemetry.fixedwing_metrics())
        assert hud.throttle_percentage == 0.0 and abs(hud.absolute_altitude_m - home.absolute_altitude_m) < 0.05
        assert abs(await first(drone.telemetry.unix_epoch_time()) / 1e6 - time.time()) < 5.0
        # a mission: 3 waypoints flown through, a 2 s loiter at the last
        lat = lambda north: home.latitude_deg + north / 111_195.0
        MI = m_mission.MissionItem
        item = lambda north, alt, loiter=nan: MI(lat(north), home.longitude_deg, alt, 3.0, True, nan, nan,
                                                 MI.CameraAction.NONE, loiter, nan, 0.5, nan, nan,
                                                 MI.VehicleAction.NONE)
        item = lambda north, alt, loiter=nan: MI(lat(north), home.longitude_deg, alt, 3.0, loiter != loiter, nan, nan,
                                                 MI.CameraAction.NONE, loiter, nan, 0.5, nan, nan,
                                                 MI.VehicleAction.NONE)
        plan = m_mission.MissionPlan([item(0.0, 3.0), item(4.0, 4.0), item(8.0, 4.0), item(12.0, 4.0, loiter=2.0)])
        await drone.mission.upload_mission(plan)
        await drone.action.arm()
        await drone.mission.start_mission()
        await until(drone.mission.mission_progress(), lambda p: p.current == p.total, 90)
        assert await drone.mission.is_mission_finished()
        p = await first(drone.telemetry.position())
        assert abs(p.latitude_deg - lat(12.0)) < 3e-6 and abs(p.relative_altitude_m - 4.0) < 0.3, "at the last item"
        flight = await drone.info.get_flight_information()
        assert flight.flight_uid >= 1 and flight.duration_since_arming_ms > flight.duration_since_takeoff_ms > 0, flight
        # offboard: an acceleration north, then a global position back at the mission's second point
        await drone.offboard.set_acceleration_ned(m_off.AccelerationNed(0.5, 0.0, 0.0))
        await drone.offboard.start()
        await asyncio.sleep(1.0)
        v = await first(drone.telemetry.velocity_ned())
        assert v.north_m_s > 0.2, v
        await drone.offboard.set_position_global(
            m_off.PositionGlobalYaw(lat(4.0), home.longitude_deg, 5.0, 0.0, m_off.PositionGlobalYaw.AltitudeType.REL_HOME))
        p = await until(drone.telemetry.position(),
                        lambda p: abs(p.latitude_deg - lat(4.0)) < 3e-7 and abs(p.relative_altitude_m - 5.0) < 0.1, 60)
        # terminate: the motors stop, arming is refused until a reboot
        await drone.action.terminate()
        await until(drone.telemetry.armed(), lambda a: not a, 10)
        await until(drone.telemetry.in_air(), lambda a: not a, 30)
        with pytest.raises(Exception):
            await drone.action.arm()
        await drone.action.reboot()
        await asyncio.sleep(1.0)
        await drone.action.arm()
        await drone.action.disarm()

    asyncio.run(asyncio.wait_for(fly(), 200))


def test_mavsdk_health_follows_the_navigation_filter(procs):
    """Flown from a PX4 simulator's sensors (planar-sim --px4-api without
    ODOMETRY, GNSS lost for the first 8 s of plant time): MAVSDK's
    is_global_position_ok and is_armable are false while the filter has no
    position, then true (with is_local_position_ok) once it has converged;
    the vehicle then takes off from it and lands."""
    mavsdk_port, plant = free_udp_port(), free_tcp_port()
    procs.start([bin_path("planar-sim"), "--lockstep", "--speed", "2", "--px4-api", "--no-odometry",
                 "--gps-loss", "0:8", "--link", f"tcpin:127.0.0.1:{plant}"], "sim")
    procs.start([bin_path("planar-offboard"), "run", "--api", f"udpout:127.0.0.1:{mavsdk_port}", "--gcs", "udpin:127.0.0.1:0",
                 "--plant", f"tcp:127.0.0.1:{plant}"], "daemon")

    async def fly():
        drone = System(port=free_udp_port())
        await drone.connect(system_address=f"udpin://0.0.0.0:{mavsdk_port}")
        await until(drone.core.connection_state(), lambda s: s.is_connected, 30)
        # (is_local_position_ok is not asserted here: this MAVSDK sets it from
        # SYS_STATUS and again on each LOCAL_POSITION_NED, which PX4 streams
        # whether or not its local position is valid, as this vehicle does)
        h = await first(drone.telemetry.health(), 10)
        assert not h.is_global_position_ok and not h.is_armable, h
        t0 = time.monotonic()
        h = await until(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_armable, 40)
        waited = time.monotonic() - t0
        assert h.is_local_position_ok, h
        # 8 s of no fix then EKF2_REQ_GPS_H's 10 s of GNSS, at 2x real time: about 9 s of wall
        assert waited > 3.0, f"position ok after only {waited:.1f} s"
        await drone.action.set_takeoff_altitude(3.0)
        await drone.action.arm()
        await drone.action.takeoff()
        await until(drone.telemetry.position(), lambda p: abs(p.relative_altitude_m - 3.0) < 0.2, 30)
        await drone.action.land()
        await until(drone.telemetry.armed(), lambda a: not a, 60)

    asyncio.run(asyncio.wait_for(fly(), 120))
