//! A minimal ground-station client over UDP (used by `demo` and the tests):
//! it keeps the latest telemetry, sends commands and waits for their ACKs.

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use planar_sim::wire::{decode_all, encode};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::net::UdpSocket;

/// What the client has heard.
#[derive(Debug, Default, Clone)]
pub struct Heard {
    pub heartbeat: Option<HEARTBEAT_DATA>,
    pub position: Option<LOCAL_POSITION_NED_DATA>,
    pub acks: Vec<COMMAND_ACK_DATA>,
    pub statustext: Vec<String>,
    pub target: Option<POSITION_TARGET_LOCAL_NED_DATA>,
    /// PARAM_VALUEs heard, by name.
    pub params: std::collections::HashMap<String, f32>,
    /// Every message, in order of arrival (id, plant ms when it has one).
    pub count: std::collections::HashMap<u32, usize>,
    /// The vehicle's mode changes as heard, each stamped with the plant ms
    /// of the latest position heard: from its "Mode …" STATUSTEXTs (sent at
    /// the change; the name) and from HEARTBEATs (1 Hz of wall time; the
    /// custom_mode).
    pub mode_texts: Vec<(u32, String)>,
    pub heartbeat_modes: Vec<(u32, u32)>,
}

impl Heard {
    /// The plant ms of the latest position heard (0 before one).
    fn position_ms(&self) -> u32 {
        self.position.as_ref().map_or(0, |p| p.time_boot_ms)
    }
}

pub struct GcsClient {
    sock: Arc<UdpSocket>,
    target: SocketAddr,
    seq: u8,
    pub sysid: u8,
    pub compid: u8,
    pub heard: Arc<Mutex<Heard>>,
    reader: tokio::task::JoinHandle<()>,
}

/// COMMAND_LONG to the vehicle (system 1, component 1) with params 1–7.
/// SET_POSITION_TARGET_LOCAL_NED for planar `p` = (x, altitude), with
/// velocity and acceleration when given (y, vy, ay, yaw, yaw rate always
/// ignored), to system 1, component 1, stamped `time_boot_ms`.
pub fn position_target(time_boot_ms: u32, p: [f32; 2], v: Option<[f32; 2]>, a: Option<[f32; 2]>) -> MavMessage {
    use PositionTargetTypemask as M;
    let mut mask = M::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    if v.is_none() {
        mask |= M::POSITION_TARGET_TYPEMASK_VX_IGNORE | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
    }
    if a.is_none() {
        mask |= M::POSITION_TARGET_TYPEMASK_AX_IGNORE | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE;
    }
    let v = v.unwrap_or([0.0; 2]);
    let a = a.unwrap_or([0.0; 2]);
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: p[0],
        z: -p[1],
        vx: v[0],
        vz: -v[1],
        afx: a[0],
        afz: -a[1],
        type_mask: mask,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

pub fn command_long(command: MavCmd, p: [f32; 7], confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: 1,
        target_component: 1,
        confirmation,
    })
}

/// DO_REPOSITION as MAVSDK's goto_location sends it: a COMMAND_INT in the
/// global frame (degE7, altitude AMSL), default speed, yaw unchanged.
pub fn reposition(lat_e7: i32, lon_e7: i32, alt_amsl: f32) -> MavMessage {
    MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_DO_REPOSITION,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        param1: -1.0,
        param4: f32::NAN,
        x: lat_e7,
        y: lon_e7,
        z: alt_amsl,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

impl Drop for GcsClient {
    fn drop(&mut self) {
        self.reader.abort();
    }
}

impl GcsClient {
    pub async fn connect(target: SocketAddr) -> std::io::Result<Self> {
        let sock = Arc::new(UdpSocket::bind("127.0.0.1:0").await?);
        let heard: Arc<Mutex<Heard>> = Arc::default();
        let (s, h) = (sock.clone(), heard.clone());
        let reader = tokio::spawn(async move {
            let mut buf = vec![0u8; 65536];
            loop {
                let Ok((n, _)) = s.recv_from(&mut buf).await else { continue };
                for (hdr, msg) in decode_all(&buf[..n]) {
                    if hdr.system_id != 1 {
                        continue;
                    }
                    let mut h = h.lock().expect("heard");
                    *h.count.entry(mavlink::Message::message_id(&msg)).or_default() += 1;
                    match msg {
                        MavMessage::HEARTBEAT(hb) => {
                            if h.heartbeat_modes.last().is_none_or(|m| m.1 != hb.custom_mode) {
                                let ms = h.position_ms();
                                h.heartbeat_modes.push((ms, hb.custom_mode));
                            }
                            h.heartbeat = Some(hb)
                        }
                        MavMessage::LOCAL_POSITION_NED(p) => h.position = Some(p),
                        MavMessage::COMMAND_ACK(a) => h.acks.push(a),
                        MavMessage::POSITION_TARGET_LOCAL_NED(t) => h.target = Some(t),
                        MavMessage::PARAM_VALUE(p) => {
                            // integers travel bytewise (PX4's encoding)
                            let v = match p.param_type {
                                MavParamType::MAV_PARAM_TYPE_INT32 => p.param_value.to_bits() as i32 as f32,
                                _ => p.param_value,
                            };
                            h.params.insert(p.param_id.to_str().unwrap_or("").to_string(), v);
                        }
                        MavMessage::STATUSTEXT(t) => {
                            let text = t.text.to_str().unwrap_or("").to_string();
                            if let Some(name) = text.strip_prefix("Mode ") {
                                let ms = h.position_ms();
                                h.mode_texts.push((ms, name.to_string()));
                            }
                            h.statustext.push(text);
                        }
                        _ => {}
                    }
                }
            }
        });
        Ok(Self { sock, target, seq: 0, sysid: 255, compid: 190, heard, reader })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.sock.local_addr().expect("bound")
    }

    pub async fn send(&mut self, msg: &MavMessage) {
        self.seq = self.seq.wrapping_add(1);
        let bytes =
            encode(MavHeader { system_id: self.sysid as u32, component_id: self.compid, sequence: self.seq }, msg);
        let _ = self.sock.send_to(&bytes, self.target).await;
    }

    pub async fn heartbeat(&mut self) {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            custom_mode: 0,
            mavlink_version: 3,
        }))
        .await;
    }

    pub fn snapshot(&self) -> Heard {
        self.heard.lock().expect("heard").clone()
    }

    /// Wait until `pred` holds on what was heard (polling every 5 ms).
    pub async fn wait_for(&mut self, timeout: Duration, mut pred: impl FnMut(&Heard) -> bool) -> bool {
        let deadline = tokio::time::Instant::now() + timeout;
        let mut last_hb = tokio::time::Instant::now() - Duration::from_secs(2);
        while tokio::time::Instant::now() < deadline {
            if last_hb.elapsed() >= Duration::from_secs(1) {
                self.heartbeat().await;
                last_hb = tokio::time::Instant::now();
            }
            if pred(&self.heard.lock().expect("heard")) {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        false
    }

    /// Send COMMAND_LONG and wait for its ACK, resending with an incremented
    /// `confirmation` every 500 ms (up to 5 times).
    pub async fn command(&mut self, command: MavCmd, p: [f32; 7]) -> Option<MavResult> {
        for confirmation in 0..5u8 {
            let before = self.heard.lock().expect("heard").acks.len();
            self.send(&command_long(command, p, confirmation)).await;
            let mut result = None;
            self.wait_for(Duration::from_millis(500), |h| {
                result = h.acks[before..].iter().find(|a| a.command == command).map(|a| a.result);
                result.is_some()
            })
            .await;
            if result.is_some() {
                return result;
            }
        }
        None
    }

    /// A position (+ optional velocity and acceleration) target in LOCAL_NED.
    pub async fn target(&mut self, p: [f32; 2], v: Option<[f32; 2]>, a: Option<[f32; 2]>) {
        self.target_at(0, p, v, a).await
    }

    /// The same, stamped with `time_boot_ms` (the vehicle's clock, as a
    /// ground station that knows it in lockstep sends it).
    pub async fn target_at(&mut self, time_boot_ms: u32, p: [f32; 2], v: Option<[f32; 2]>, a: Option<[f32; 2]>) {
        self.send(&position_target(time_boot_ms, p, v, a)).await;
    }

    /// Planar position (x, altitude) from the last LOCAL_POSITION_NED.
    pub fn position(&self) -> Option<(f64, f64, u32)> {
        self.heard.lock().expect("heard").position.as_ref().map(|p| (p.x as f64, -(p.z as f64), p.time_boot_ms))
    }
}

/// Arm and switch to OFFBOARD while streaming `p` at 20 Hz; true on success.
pub async fn arm_and_offboard(gcs: &mut GcsClient, p: [f32; 2]) -> bool {
    if !gcs.wait_for(Duration::from_secs(10), |h| h.heartbeat.is_some() && h.position.is_some()).await {
        return false;
    }
    if gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await
        != Some(MavResult::MAV_RESULT_ACCEPTED)
    {
        return false;
    }
    for _ in 0..10 {
        gcs.target(p, None, None).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    gcs.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await
        == Some(MavResult::MAV_RESULT_ACCEPTED)
}
