//! What the vehicle tells ground stations: HEARTBEAT, the telemetry streams
//! (intervals settable with SET_MESSAGE_INTERVAL), messages on request
//! (REQUEST_MESSAGE), the controller's NAMED_VALUE_FLOATs, STATUSTEXT.

use super::{Dest, Mode, Out, PeerId, Vehicle};
use mavlink::dialects::common::*;
use mavlink::MessageData;
use planar_sim::ned;

/// A text as STATUSTEXT messages: one (id 0) when it fits the 50-byte field,
/// else chunks of 50 bytes under one non-zero `id` with `chunk_seq` 0, 1, …,
/// the last shorter than 50 (an empty one when the text is a multiple of
/// 50), as the MAVLink spec has receivers reassemble them.
pub fn statustext(severity: MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    let bytes = text.as_bytes();
    let msg = |chunk: &[u8], id: u16, seq: u8| {
        let mut t = [0u8; 50];
        t[..chunk.len()].copy_from_slice(chunk);
        MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity, text: t.into(), id, chunk_seq: seq })
    };
    if bytes.len() <= 50 {
        return vec![msg(bytes, 0, 0)];
    }
    let mut out: Vec<MavMessage> =
        bytes.chunks(50).enumerate().map(|(k, c)| msg(c, id, k.min(255) as u8)).take(256).collect();
    if bytes.len() % 50 == 0 && out.len() < 256 {
        out.push(msg(&[], id, out.len() as u8));
    }
    out
}

impl Vehicle {
    /// SET_MESSAGE_INTERVAL from `peer`: on the link it came on (as PX4's
    /// per-instance streams). False for a message that is not a stream.
    pub(super) fn set_interval(&mut self, peer: PeerId, id: u32, us: f32, now: f64) -> bool {
        let l = self.link_of(peer);
        self.links[l].set_interval(id, us, now)
    }

    /// The heartbeat (every link, once a second, never scaled: PX4's is a
    /// constant-rate stream) and each link's streams that are due.
    pub(super) fn telemetry(&mut self, now: f64, out: &mut Vec<Out>) {
        if now >= self.next_heartbeat {
            out.push(Out { dest: Dest::AllGcs, msg: self.heartbeat() });
            self.next_heartbeat = if self.next_heartbeat == 0.0 { now + 1.0 } else { self.next_heartbeat + 1.0 };
            if self.next_heartbeat < now {
                self.next_heartbeat = now + 1.0;
            }
        }
        let mut links = std::mem::take(&mut self.links);
        let mut msgs = Vec::new();
        for (l, link) in links.iter_mut().enumerate() {
            link.due(now, |id, o| self.stream(id, o), &mut msgs);
            out.extend(msgs.drain(..).map(|msg| Out { dest: Dest::Link(l), msg }));
        }
        self.links = links;
    }

    /// The messages of stream `id` now (none when there is nothing yet).
    fn stream(&self, id: u32, out: &mut Vec<MavMessage>) {
        if id == NAMED_VALUE_FLOAT_DATA::ID {
            out.extend(self.named_values());
        } else if let Some(m) = self.message(id) {
            out.push(m);
        }
    }

    pub fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode.custom_mode(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: base,
            system_status: if self.plant_lost {
                MavState::MAV_STATE_CRITICAL
            } else if self.armed {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }

    pub(super) fn home_position(&self) -> MavMessage {
        let g = self.geo();
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: (g.lat * 1e7).round() as i32,
            longitude: (g.lon * 1e7).round() as i32,
            altitude: (g.alt * 1000.0).round() as i32,
            x: self.home.x as f32,
            z: -self.home.y as f32,
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        })
    }

    /// MISSION_CURRENT: ACTIVE while flying the plan; COMPLETE once it was
    /// flown to its end, until the plan or its current item changes (as
    /// PX4: MAVSDK's progress and is_mission_finished read it); else
    /// NOT_STARTED.
    pub(super) fn mission_current(&self) -> MavMessage {
        let complete = self.mission_complete == Some((self.mission.version, self.mission.current()));
        match (&self.exec, self.mode) {
            (Some(e), Mode::Mission) if !e.finished => {
                self.mission.current_msg_with(MissionState::MISSION_STATE_ACTIVE)
            }
            _ if complete => self.mission.current_msg_with(MissionState::MISSION_STATE_COMPLETE),
            _ => self.mission.current_msg(),
        }
    }

    /// One message by id (telemetry or on request); None if the vehicle
    /// does not have it (or not yet: no plant state).
    pub(super) fn message(&self, id: u32) -> Option<MavMessage> {
        let ms = (self.plant_time() * 1000.0) as u32;
        let x = self.plant.map(|p| p.x);
        Some(match id {
            HEARTBEAT_DATA::ID => self.heartbeat(),
            AUTOPILOT_VERSION_DATA::ID => MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                flight_sw_version: 0x0001_0000,
                uid: 0x504c_414e_4152, // "PLANAR"
                ..Default::default()
            }),
            HOME_POSITION_DATA::ID => self.home_position(),
            FENCE_STATUS_DATA::ID => self.fence_status(),
            LOCAL_POSITION_NED_DATA::ID => {
                let x = x?;
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: ms,
                    x: x[0] as f32,
                    y: 0.0,
                    z: -x[1] as f32,
                    vx: x[3] as f32,
                    vy: 0.0,
                    vz: -x[4] as f32,
                })
            }
            GLOBAL_POSITION_INT_DATA::ID => {
                // the plane through home at MIS_PLANE_HDG: planar x along it, y up (AMSL = home + y)
                let x = x?;
                let g = self.geo();
                let (s, c) = g.heading_deg.to_radians().sin_cos();
                let (lat, lon) = g.lat_lon(x[0] * c, x[0] * s);
                let cm = |v: f64| (v * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat,
                    lon,
                    alt: ((g.alt + x[1]) * 1000.0).round() as i32,
                    relative_alt: ((x[1] - self.home.y) * 1000.0).round() as i32,
                    vx: cm(x[3] * c),
                    vy: cm(x[3] * s),
                    vz: cm(-x[4]),
                    hdg: (g.heading_deg.rem_euclid(360.0) * 100.0).round() as u16 % 36000,
                })
            }
            ATTITUDE_DATA::ID => {
                let x = x?;
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    pitch: ned::pitch_of(x[2]) as f32,
                    pitchspeed: -x[5] as f32,
                    ..Default::default()
                })
            }
            ATTITUDE_QUATERNION_DATA::ID => {
                let x = x?;
                let [q1, q2, q3, q4] = ned::quaternion_of(x[2]);
                MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: ms,
                    q1,
                    q2,
                    q3,
                    q4,
                    pitchspeed: -x[5] as f32,
                    ..Default::default()
                })
            }
            POSITION_TARGET_LOCAL_NED_DATA::ID => {
                let echo = &self.offboard_target.as_ref()?.echo;
                MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms: ms,
                    x: echo.x,
                    y: echo.y,
                    z: echo.z,
                    vx: echo.vx,
                    vy: echo.vy,
                    vz: echo.vz,
                    afx: echo.afx,
                    afy: echo.afy,
                    afz: echo.afz,
                    yaw: echo.yaw,
                    yaw_rate: echo.yaw_rate,
                    type_mask: echo.type_mask,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                })
            }
            EXTENDED_SYS_STATE_DATA::ID => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: self.landed_state(),
            }),
            ESTIMATOR_STATUS_DATA::ID => self.estimator_status(),
            SYS_STATUS_DATA::ID => {
                let (present, enabled, health) = self.sensor_bits();
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: present,
                    onboard_control_sensors_enabled: enabled,
                    onboard_control_sensors_health: health,
                    load: 0,
                    // no battery: "unknown" in every battery field, as the spec has it
                    voltage_battery: u16::MAX,
                    current_battery: -1,
                    battery_remaining: -1,
                    ..Default::default()
                })
            }
            GPS_RAW_INT_DATA::ID => {
                // the global position source: the plant state on the plane through home
                let m = self.message(GLOBAL_POSITION_INT_DATA::ID);
                let fix = if self.plant.is_some() && !self.plant_lost {
                    GpsFixType::GPS_FIX_TYPE_3D_FIX
                } else {
                    GpsFixType::GPS_FIX_TYPE_NO_FIX
                };
                let (lat, lon, alt, vel) = match m {
                    Some(MavMessage::GLOBAL_POSITION_INT(g)) => {
                        (g.lat, g.lon, g.alt, (g.vx as f64).hypot(g.vy as f64).round().min(65534.0) as u16)
                    }
                    _ => (0, 0, 0, u16::MAX),
                };
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: (self.plant_time() * 1e6) as u64,
                    lat,
                    lon,
                    alt,
                    // accuracy and satellites: unknown (the position is the plant's, not a receiver's)
                    eph: u16::MAX,
                    epv: u16::MAX,
                    vel,
                    cog: u16::MAX,
                    fix_type: fix,
                    satellites_visible: u8::MAX,
                    ..Default::default()
                })
            }
            MISSION_CURRENT_DATA::ID => self.mission_current(),
            GPS_GLOBAL_ORIGIN_DATA::ID => self.gps_global_origin(),
            FLIGHT_INFORMATION_DATA::ID => MavMessage::FLIGHT_INFORMATION(FLIGHT_INFORMATION_DATA {
                // as PX4 fills them: boot-relative (here plant) times in µs,
                // 0 before the first arming / takeoff
                arming_time_utc: self.armed_at.map_or(0, |t| (t * 1e6) as u64),
                takeoff_time_utc: self.took_off_at.map_or(0, |t| (t * 1e6) as u64),
                flight_uuid: self.flights,
                time_boot_ms: ms,
                landing_time: 0,
            }),
            ALTITUDE_DATA::ID => {
                // the ground is flat at planar y = 0, the AMSL altitude of the global origin
                let x = x?;
                let g = self.geo();
                MavMessage::ALTITUDE(ALTITUDE_DATA {
                    time_usec: (self.plant_time() * 1e6) as u64,
                    altitude_monotonic: (g.alt + x[1]) as f32,
                    altitude_amsl: (g.alt + x[1]) as f32,
                    altitude_local: x[1] as f32,
                    altitude_relative: (x[1] - self.home.y) as f32,
                    altitude_terrain: g.alt as f32,
                    bottom_clearance: x[1] as f32,
                })
            }
            VFR_HUD_DATA::ID => {
                // no airspeed sensor: airspeed is the ground speed along the plane
                let x = x?;
                let g = self.geo();
                MavMessage::VFR_HUD(VFR_HUD_DATA {
                    airspeed: x[3].abs() as f32,
                    groundspeed: x[3].abs() as f32,
                    alt: (g.alt + x[1]) as f32,
                    climb: x[4] as f32,
                    heading: g.heading_deg.rem_euclid(360.0).round() as i16 % 360,
                    throttle: (100.0 * self.last_input.thrust / self.config.model.thrust_max).round().clamp(0.0, 100.0)
                        as u16,
                })
            }
            SYSTEM_TIME_DATA::ID => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: self.unix_time_at_start.map_or(0, |t0| ((t0 + self.wall_now) * 1e6) as u64),
                time_boot_ms: ms,
            }),
            ODOMETRY_DATA::ID => {
                let x = x?;
                MavMessage::ODOMETRY(ned::odometry(&x, (self.plant_time() * 1e6) as u64))
            }
            HIGHRES_IMU_DATA::ID => {
                // body FRD: the specific force is the thrust along −z (the
                // model's; the wind's force is not in it), the rate is pitch's
                let x = x?;
                let f = self.applied_input().thrust / self.config.model.mass;
                use HighresImuUpdatedFlags as U;
                MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                    time_usec: (self.plant_time() * 1e6) as u64,
                    zacc: -f as f32,
                    ygyro: -x[5] as f32,
                    xmag: f32::NAN,
                    ymag: f32::NAN,
                    zmag: f32::NAN,
                    abs_pressure: f32::NAN,
                    diff_pressure: f32::NAN,
                    pressure_alt: f32::NAN,
                    temperature: f32::NAN,
                    fields_updated: U::HIGHRES_IMU_UPDATED_XACC
                        | U::HIGHRES_IMU_UPDATED_YACC
                        | U::HIGHRES_IMU_UPDATED_ZACC
                        | U::HIGHRES_IMU_UPDATED_XGYRO
                        | U::HIGHRES_IMU_UPDATED_YGYRO
                        | U::HIGHRES_IMU_UPDATED_ZGYRO,
                    ..Default::default()
                })
            }
            ACTUATOR_OUTPUT_STATUS_DATA::ID => {
                // the two rotors' commanded thrusts, each over its largest
                let m = &self.config.model;
                let r = m.unmix(self.applied_input());
                let mut actuator = [0.0f32; 32];
                actuator[0] = (r.u1 / m.rotor_thrust_max) as f32;
                actuator[1] = (r.u2 / m.rotor_thrust_max) as f32;
                MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
                    time_usec: (self.plant_time() * 1e6) as u64,
                    active: 2,
                    actuator,
                })
            }
            HIL_STATE_QUATERNION_DATA::ID => {
                // the plant state as ground truth, in the global frame
                let x = x?;
                let Some(MavMessage::GLOBAL_POSITION_INT(gp)) = self.message(GLOBAL_POSITION_INT_DATA::ID) else {
                    return None;
                };
                let f = self.applied_input().thrust / self.config.model.mass;
                let mg = |a: f64| (a / 9.80665 * 1000.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
                MavMessage::HIL_STATE_QUATERNION(HIL_STATE_QUATERNION_DATA {
                    time_usec: (self.plant_time() * 1e6) as u64,
                    attitude_quaternion: ned::quaternion_of(x[2]),
                    pitchspeed: -x[5] as f32,
                    lat: gp.lat,
                    lon: gp.lon,
                    alt: gp.alt,
                    vx: gp.vx,
                    vy: gp.vy,
                    vz: gp.vz,
                    ind_airspeed: (x[3].abs() * 100.0).round().min(65535.0) as u16,
                    true_airspeed: (x[3].abs() * 100.0).round().min(65535.0) as u16,
                    zacc: mg(-f),
                    ..Default::default()
                })
            }
            _ => return None,
        })
    }

    /// GPS_GLOBAL_ORIGIN: where the local frame's (0, 0, 0) is, the
    /// configured home location (`[vehicle] home_lat`, `home_lon`,
    /// `home_alt`; DO_SET_HOME moves it) at planar x = 0, y = 0.
    pub(super) fn gps_global_origin(&self) -> MavMessage {
        let g = self.geo();
        MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
            latitude: (g.lat * 1e7).round() as i32,
            longitude: (g.lon * 1e7).round() as i32,
            altitude: (g.alt * 1000.0).round() as i32,
            time_usec: (self.plant_time() * 1e6) as u64,
        })
    }

    /// The input the plant is given: the last computed, zero when disarmed.
    fn applied_input(&self) -> planar_sim::Input {
        if self.armed {
            self.last_input
        } else {
            planar_sim::Input::ZERO
        }
    }

    /// Landed state from the plant state: on the ground when at or below
    /// home's altitude and not moving vertically; taking off and landing
    /// while those modes fly.
    pub(super) fn landed_state(&self) -> MavLandedState {
        let on_ground = self.plant.is_none_or(|p| p.x[1] <= self.home.y + 0.05 && p.x[4].abs() < 0.1);
        match (on_ground, self.armed, self.mode) {
            (true, _, _) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            (false, true, Mode::Takeoff) => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            (false, true, Mode::Land) => MavLandedState::MAV_LANDED_STATE_LANDING,
            (false, _, _) => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        }
    }

    /// SYS_STATUS sensor bits (present, enabled, healthy). The plant state is
    /// the gyro, accelerometer and global position source (GPS bit: MAVSDK
    /// and QGC read global-position health from it), healthy while it comes
    /// in. The heading, which a multicopter's magnetometer gives, is the
    /// plane's (MIS_PLANE_HDG) and always known: the 3D_MAG bit says so
    /// (MAVSDK's `health_all_ok` needs it, as it needs a calibrated
    /// magnetometer on PX4), healthy on the same terms. The controller bits are enabled while armed and unhealthy after a
    /// QP fallback; PREARM_CHECK is healthy when arming would be accepted.
    pub(super) fn sensor_bits(&self) -> (MavSysStatusSensor, MavSysStatusSensor, MavSysStatusSensor) {
        use MavSysStatusSensor as S;
        let sensors = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | S::MAV_SYS_STATUS_SENSOR_3D_MAG
            | S::MAV_SYS_STATUS_SENSOR_GPS;
        let control = S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
        let present = sensors | control | S::MAV_SYS_STATUS_PREARM_CHECK;
        let mut enabled = sensors | S::MAV_SYS_STATUS_PREARM_CHECK;
        if self.armed {
            enabled |= control;
        }
        let plant_ok = self.plant.is_some() && !self.plant_lost;
        let mut health = S::empty();
        if plant_ok {
            health |= sensors | S::MAV_SYS_STATUS_PREARM_CHECK;
            // flown from the navigation filter: its position validity and pre-arm check
            if !self.position_ok() {
                health.remove(S::MAV_SYS_STATUS_SENSOR_GPS);
            }
            if self.nav_prearm().is_err() {
                health.remove(S::MAV_SYS_STATUS_PREARM_CHECK);
            }
        }
        if !self.last_cmd.faults.any() {
            health |= control;
        }
        (present, enabled, health)
    }

    /// The controller's inner values as NAMED_VALUE_FLOATs: the two CLFs,
    /// the attitude QP's slack, and `step_us`, the wall time of the last
    /// control step (estimator, cascade and mode logic) as the shell timed it.
    pub fn named_values(&self) -> Vec<MavMessage> {
        let ms = (self.plant_time() * 1000.0) as u32;
        [
            ("V_pos", self.last_cmd.v_pos),
            ("V_att", self.last_cmd.v_att),
            ("slack", self.last_cmd.slack),
            ("step_us", self.step_time_us),
        ]
        .iter()
        .map(|(n, v)| {
            MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
                time_boot_ms: ms,
                value: *v as f32,
                name: (*n).into(),
            })
        })
        .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text_of(m: &MavMessage) -> (u16, u8, Vec<u8>) {
        let MavMessage::STATUSTEXT(s) = m else { panic!("{m:?}") };
        (s.id, s.chunk_seq, s.text.iter().copied().take_while(|b| *b != 0).collect())
    }

    #[test]
    fn long_texts_are_chunked_as_the_spec_says() {
        let sev = MavSeverity::MAV_SEVERITY_WARNING;
        assert_eq!(
            statustext(sev, "short", 9).iter().map(text_of).collect::<Vec<_>>(),
            vec![(0, 0, b"short".to_vec())]
        );
        let long: String = (0..130).map(|i| (b'a' + (i % 26) as u8) as char).collect();
        let parts: Vec<_> = statustext(sev, &long, 7).iter().map(text_of).collect();
        assert_eq!(parts.len(), 3);
        assert!(parts.iter().enumerate().all(|(k, p)| p.0 == 7 && p.1 == k as u8));
        let joined: Vec<u8> = parts.iter().flat_map(|p| p.2.clone()).collect();
        assert_eq!(joined, long.as_bytes());
        // a multiple of 50 ends with an empty chunk
        let hundred = "x".repeat(100);
        let parts: Vec<_> = statustext(sev, &hundred, 3).iter().map(text_of).collect();
        assert_eq!(parts.len(), 3);
        assert!(parts[2].2.is_empty());
    }
}
