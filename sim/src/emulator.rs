//! The plant emulator: a pure core ([`Emulator`]) that steps the model, and
//! an I/O shell ([`serve`]) that speaks MAVLink over one link, in lockstep
//! or real time.

use crate::disturbance::{Noise, NoiseStd, Wind};
use crate::link::{Incoming, Link};
use crate::model::{External, Input, PlanarParams, State};
use crate::ned;
use crate::realism::{DelayLine, Rotors};
use crate::sensors::{SensorConfig, Sensors};
use crate::wire::Address;
use mavlink::dialects::common::{
    MavAutopilot, MavLandedState, MavMessage, MavModeFlag, MavState, MavType, MavVtolState, EXTENDED_SYS_STATE_DATA,
    HEARTBEAT_DATA,
};
use mavlink::MavHeader;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};

/// The emulator's own ids (not the vehicle's 1/1).
pub const SYSID: u8 = 1;
pub const COMPID: u8 = 160;

#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    pub params: PlanarParams,
    /// Step (s).
    pub dt: f64,
    pub x0: State,
    pub wind: Wind,
    pub noise: NoiseStd,
    pub seed: u64,
    /// Real time: cut the motors when no setpoint came for this long (s).
    pub setpoint_timeout: f64,
    /// MAVLink 2 signing of the link (`--signing FILE`): frames out signed,
    /// unsigned frames in dropped (see [`crate::signing`]).
    pub signing: Option<crate::signing::Key>,
    /// The state is reported this late (s, whole steps; `--delay`).
    pub delay: f64,
    /// Rotor thrust lag, first order (s; `--motor-tau`); 0: none.
    pub motor_tau: f64,
    /// PX4's simulator API (`--px4-api`) in place of the plant protocol.
    pub px4: Option<Px4Sim>,
}

/// How the emulator speaks PX4's simulator API ([`crate::px4sim`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Px4Sim {
    /// The motors the per-motor outputs drive.
    pub layout: crate::motors::MotorLayout,
    /// Where the plane is on the earth (HIL_GPS, HIL_STATE_QUATERNION).
    pub origin: crate::px4sim::Origin,
    /// Send ODOMETRY every step too (as a simulator that has mocap or
    /// vision); without it the autopilot flies from HIL_STATE_QUATERNION.
    pub odometry: bool,
    /// HIL_SENSOR's and HIL_GPS's models (PX4's gazebo-classic ones by
    /// default; [`SensorConfig::ideal`] for the exact values).
    pub sensors: SensorConfig,
    /// The seed of the sensors' noise.
    pub sensor_seed: u64,
}

impl Default for Px4Sim {
    fn default() -> Self {
        Self {
            layout: Default::default(),
            origin: Default::default(),
            odometry: true,
            sensors: SensorConfig::default(),
            sensor_seed: 1,
        }
    }
}

/// HIL_GPS's rate with the ideal sensors (Hz; [`SensorConfig::ideal`]);
/// PX4's model sends 5 Hz ([`crate::sensors::GpsModel`]).
pub const GPS_RATE: f64 = 10.0;

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            params: PlanarParams::default(),
            dt: 0.01,
            x0: State::zeros(),
            wind: Wind::default(),
            noise: NoiseStd::default(),
            seed: 1,
            setpoint_timeout: 0.5,
            signing: None,
            delay: 0.0,
            motor_tau: 0.0,
            px4: None,
        }
    }
}

/// The pure plant: state, held input, ground contact, time.
pub struct Emulator {
    pub cfg: EmulatorConfig,
    pub x: State,
    pub time_usec: u64,
    pub input: Input,
    pub landed: bool,
    noise: Noise,
    rotors: Rotors,
    delay: DelayLine,
    /// What the plant reports for the current step (noisy, delayed).
    measured: State,
    /// PX4's API: the sensor models (HIL_SENSOR, HIL_GPS).
    sensors: Option<Sensors>,
    /// Said that outputs came for motors this plant does not have.
    warned_motors: bool,
}

impl Emulator {
    pub fn new(cfg: EmulatorConfig) -> Self {
        let noise = Noise::new(cfg.noise, cfg.seed);
        let x = cfg.x0;
        let rotors = Rotors::new(cfg.motor_tau);
        let delay = DelayLine::new(cfg.delay, cfg.dt);
        let sensors = cfg.px4.map(|p| Sensors::new(p.sensors, cfg.dt, p.sensor_seed));
        let mut e = Self {
            cfg,
            x,
            time_usec: 0,
            input: Input::ZERO,
            landed: false,
            noise,
            rotors,
            delay,
            measured: x,
            sensors,
            warned_motors: false,
        };
        e.ground_contact();
        e.measure();
        e
    }

    /// The report of this step's state: measured with noise, through the delay.
    fn measure(&mut self) {
        let y = self.noise.measure(&self.x);
        self.measured = self.delay.push(y);
    }

    pub fn time(&self) -> f64 {
        self.time_usec as f64 * 1e-6
    }

    /// The state as the plant reports it (with measurement noise, and
    /// `delay` late), stamped with the plant time now; a resend in the same
    /// step is the same report.
    pub fn state_message(&mut self) -> MavMessage {
        MavMessage::ODOMETRY(ned::odometry(&self.measured, self.time_usec))
    }

    /// A step's messages on PX4's simulator API: HIL_SENSOR (its time
    /// is the lockstep clock) and HIL_GPS when one is due, through the
    /// sensor models ([`crate::sensors`]), HIL_STATE_QUATERNION (ground
    /// truth, exact), and ODOMETRY (the measured state) when the config
    /// says so.
    pub fn px4_messages(&mut self, out: &mut Vec<MavMessage>) {
        let Some(px4) = self.cfg.px4 else { return };
        let (acc, g, t) = (self.acceleration(), self.cfg.params.gravity, self.time_usec);
        let sensors = self.sensors.get_or_insert_with(|| Sensors::new(px4.sensors, self.cfg.dt, px4.sensor_seed));
        out.push(MavMessage::HIL_SENSOR(sensors.hil_sensor(&self.x, acc, g, &px4.origin, t)));
        if let Some(fix) = sensors.hil_gps(&self.x, &px4.origin, t) {
            out.push(MavMessage::HIL_GPS(fix));
        }
        out.push(MavMessage::HIL_STATE_QUATERNION(crate::px4sim::hil_state_quaternion(
            &self.x,
            acc,
            g,
            &px4.origin,
            t,
        )));
        if px4.odometry {
            out.push(self.state_message());
        }
    }

    /// The acceleration now (m/s², planar), from the thrust the rotors give
    /// and the wind; zero while resting on the ground.
    pub fn acceleration(&self) -> [f64; 2] {
        if self.landed {
            return [0.0, 0.0];
        }
        let p = &self.cfg.params;
        let f = if self.cfg.motor_tau > 0.0 { p.mix(self.rotors.actual).thrust } else { self.input.thrust };
        let w = self.cfg.wind.at(self.time());
        let th = self.x[2];
        [(f * th.sin() + w.force_x) / p.mass, (f * th.cos() + w.force_y) / p.mass - p.gravity]
    }

    /// Apply a setpoint message; returns the `time_usec` it answers. On
    /// PX4's API a HIL_ACTUATOR_CONTROLS carries one output per motor
    /// (nothing while its armed bit is clear).
    pub fn apply(&mut self, msg: &MavMessage) -> Option<u64> {
        match msg {
            MavMessage::HIL_ACTUATOR_CONTROLS(c) if self.cfg.px4.is_some() => {
                let layout = self.cfg.px4.map(|p| p.layout).unwrap_or_default();
                let armed = c.mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if !self.warned_motors && c.controls[layout.count.min(16)..].iter().any(|&u| u != 0.0) {
                    self.warned_motors = true;
                    tracing::warn!(
                        "HIL_ACTUATOR_CONTROLS drives motors past this plant's {} (the autopilot's CA_ROTOR_COUNT differs?): those outputs are ignored",
                        layout.count
                    );
                }
                self.input =
                    if armed { self.cfg.params.mix(layout.rotor_thrusts_of(&c.controls)) } else { Input::ZERO };
                Some(c.time_usec)
            }
            MavMessage::HIL_ACTUATOR_CONTROLS(c) => {
                self.input = ned::input_from_controls(&c.controls, &self.cfg.params);
                Some(c.time_usec)
            }
            MavMessage::SET_ACTUATOR_CONTROL_TARGET(c) if c.group_mlx == 0 => {
                self.input = ned::input_from_controls(&c.controls, &self.cfg.params);
                Some(c.time_usec)
            }
            _ => None,
        }
    }

    /// Whether the vehicle rests on the ground, as EXTENDED_SYS_STATE.
    pub fn landed_message(&self) -> MavMessage {
        MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: if self.landed {
                MavLandedState::MAV_LANDED_STATE_ON_GROUND
            } else {
                MavLandedState::MAV_LANDED_STATE_IN_AIR
            },
        })
    }

    /// Cut the motors (setpoint stream lost).
    pub fn cut_motors(&mut self) {
        self.input = Input::ZERO;
    }

    /// Advance one step with the held input.
    pub fn step(&mut self) {
        let t = self.time();
        let ext: External = self.cfg.wind.at(t + 0.5 * self.cfg.dt);
        let next = self.rotors.step(&self.cfg.params, self.input, ext, &self.x, self.cfg.dt);
        self.x = if next.iter().all(|v| v.is_finite()) { next } else { self.x };
        self.time_usec += (self.cfg.dt * 1e6).round() as u64;
        self.ground_contact();
        self.measure();
    }

    /// The ground at y = 0: the vehicle rests on it level and never goes
    /// through; it is landed while it rests there.
    fn ground_contact(&mut self) {
        if self.x[1] <= 0.0 {
            let lift = self.input.thrust * self.x[2].cos() - self.cfg.params.hover_thrust();
            self.x[1] = 0.0;
            if self.x[4] < 0.0 || lift <= 0.0 {
                self.x[3] = 0.0;
                self.x[4] = 0.0;
                self.x[2] = 0.0;
                self.x[5] = 0.0;
            }
            self.landed = lift <= 0.0;
        } else {
            self.landed = false;
        }
    }
}

/// Run mode of the shell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Advance only when the setpoint answering the last state has arrived;
    /// `speed` > 0 paces plant time at that multiple of the wall clock
    /// (0 = as fast as the controller answers).
    Lockstep { speed: f64 },
    /// Step on the wall clock, holding the last setpoint.
    RealTime,
}

/// A per-step record for `--log-csv`.
#[derive(Debug, Clone, Copy)]
pub struct Record {
    pub t: f64,
    pub x: State,
    pub input: Input,
    pub landed: bool,
}

impl Record {
    pub const CSV_HEADER: &'static str = "t,x,y,theta,vx,vy,omega,F,M,landed";

    /// One CSV line (no newline), in the columns of [`Self::CSV_HEADER`].
    pub fn csv_line(&self) -> String {
        let x = self.x;
        format!(
            "{:.4},{},{},{},{},{},{},{},{},{}",
            self.t, x[0], x[1], x[2], x[3], x[4], x[5], self.input.thrust, self.input.torque, self.landed as u8
        )
    }
}

/// Wait for SIGINT or SIGTERM (the binaries' shutdown signal).
pub async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("signal handler");
        tokio::select! { _ = ctrl_c => {}, _ = term.recv() => {} }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

/// The plant's side of the wire: sequence numbers and signing.
struct Wire {
    seq: u8,
    signing: crate::signing::Signing,
}

impl Wire {
    fn frame(&mut self, msg: &MavMessage) -> Vec<u8> {
        let mut out = Vec::with_capacity(64);
        self.frame_into(msg, &mut out);
        out
    }

    /// Append the frame of `msg` to `out`.
    fn frame_into(&mut self, msg: &MavMessage, out: &mut Vec<u8>) {
        self.seq = self.seq.wrapping_add(1);
        let header = MavHeader { system_id: SYSID as u32, component_id: COMPID, sequence: self.seq };
        if self.signing.enabled() {
            out.extend_from_slice(&self.signing.encode(header, msg, 0, crate::link::signing_now()));
        } else {
            crate::wire::encode_into(out, header, msg);
        }
    }

    /// Whether a frame passes the signature check (always, without a key).
    fn admit(&mut self, m: &Incoming) -> bool {
        !self.signing.enabled() || self.signing.check(&m.raw, crate::link::signing_now()).accepted()
    }
}

/// Serve the plant on `address` until `shutdown` turns true. Each step's
/// record goes to `records` when given.
pub async fn serve(
    cfg: EmulatorConfig,
    address: Address,
    pacing: Pacing,
    mut shutdown: watch::Receiver<bool>,
    records: Option<mpsc::UnboundedSender<Record>>,
    ready: Option<tokio::sync::oneshot::Sender<Option<std::net::SocketAddr>>>,
) -> anyhow::Result<()> {
    let (tx, mut rx) = mpsc::channel::<Incoming>(1024);
    // In lockstep the answer to each state comes within microseconds: poll for it.
    let poll = match pacing {
        Pacing::Lockstep { .. } => crate::link::plant_link_poll(),
        Pacing::RealTime => Duration::ZERO,
    };
    let link = Link::open_polling(0, &address, tx, poll).await?;
    if let Some(r) = ready {
        let _ = r.send(link.local_addr());
    }
    let mut wire = Wire { seq: 0, signing: crate::signing::Signing::new(cfg.signing) };
    let mut emu = Emulator::new(cfg);
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GENERIC,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let start = Instant::now();
    let mut next_heartbeat = Instant::now();
    let mut last_setpoint = Instant::now();
    let mut cut = false;
    let dt = emu.cfg.dt;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(dt));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // Lockstep: the state is sent again when no answer came for this long,
    // so that a late-starting controller still gets one. One timer, re-armed
    // per step: a new tokio interval per step would complete its first tick
    // only at the timer wheel's next millisecond, and that would pace the
    // whole loop at about 1 ms a step.
    let resend_every = Duration::from_millis(100);
    let resend = tokio::time::sleep(resend_every);
    tokio::pin!(resend);
    let mut step_msgs = Vec::with_capacity(4);
    let mut state: Vec<u8> = Vec::with_capacity(1024);
    loop {
        if *shutdown.borrow() {
            return Ok(());
        }
        if Instant::now() >= next_heartbeat {
            link.send(None, &wire.frame(&heartbeat)).await;
            link.send(None, &wire.frame(&emu.landed_message())).await;
            next_heartbeat += Duration::from_secs(1);
        }
        // the step's messages (the state, or PX4's sensors, GPS and truth)
        // in one write; both buffers are reused from step to step
        step_msgs.clear();
        if emu.cfg.px4.is_some() {
            emu.px4_messages(&mut step_msgs);
        } else {
            step_msgs.push(emu.state_message());
        }
        state.clear();
        for m in &step_msgs {
            wire.frame_into(m, &mut state);
        }
        link.send(None, &state).await;
        match pacing {
            Pacing::Lockstep { speed } => {
                // Wait for the answer to this state; resend the state every
                // 100 ms so that a late-starting controller still gets one.
                let want = emu.time_usec;
                resend.as_mut().reset(tokio::time::Instant::now() + resend_every);
                loop {
                    tokio::select! {
                        _ = shutdown.changed() => return Ok(()),
                        _ = &mut resend => {
                            resend.as_mut().reset(tokio::time::Instant::now() + resend_every);
                            link.send(None, &state).await;
                            if Instant::now() >= next_heartbeat {
                                link.send(None, &wire.frame(&heartbeat)).await;
                                next_heartbeat += Duration::from_secs(1);
                            }
                        }
                        m = rx.recv() => {
                            let Some(m) = m else { return Ok(()) };
                            if !wire.admit(&m) {
                                continue;
                            }
                            if let Some(t) = emu.apply(&m.msg) {
                                if t == want { break; }
                            }
                        }
                    }
                }
                if speed > 0.0 {
                    let due = start + Duration::from_secs_f64((emu.time() + dt) / speed);
                    tokio::time::sleep_until(due.into()).await;
                }
            }
            Pacing::RealTime => {
                tokio::select! {
                    _ = shutdown.changed() => return Ok(()),
                    _ = tick.tick() => {}
                }
                while let Ok(m) = rx.try_recv() {
                    if wire.admit(&m) && emu.apply(&m.msg).is_some() {
                        last_setpoint = Instant::now();
                        if cut {
                            tracing::info!("setpoint stream back: motors enabled");
                            cut = false;
                        }
                    }
                }
                if last_setpoint.elapsed().as_secs_f64() > emu.cfg.setpoint_timeout {
                    if !cut && emu.input != Input::ZERO {
                        tracing::warn!("no setpoint for {:.1} s: motors cut", emu.cfg.setpoint_timeout);
                    }
                    cut = true;
                    emu.cut_motors();
                }
            }
        }
        if let Some(r) = &records {
            let _ = r.send(Record { t: emu.time(), x: emu.x, input: emu.input, landed: emu.landed });
        }
        emu.step();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rests_on_the_ground_and_lifts_off() {
        let mut e = Emulator::new(EmulatorConfig::default());
        for _ in 0..100 {
            e.step();
        }
        assert_eq!(e.x[1], 0.0);
        assert!(e.landed);
        e.input = Input::new(12.0, 0.0);
        for _ in 0..100 {
            e.step();
        }
        assert!(e.x[1] > 0.5 && !e.landed);
        e.input = Input::ZERO;
        for _ in 0..300 {
            e.step();
        }
        assert_eq!(e.x[1], 0.0, "never below the ground");
        assert!(e.landed);
    }

    #[test]
    fn applies_actuator_controls_and_answers_their_time() {
        let mut e =
            Emulator::new(EmulatorConfig { x0: State::new(0.0, 5.0, 0.0, 0.0, 0.0, 0.0), ..Default::default() });
        let p = e.cfg.params;
        let msg = MavMessage::HIL_ACTUATOR_CONTROLS(ned::actuator_controls(
            Input::new(p.hover_thrust(), 0.0),
            &p,
            42,
            true,
            true,
        ));
        assert_eq!(e.apply(&msg), Some(42));
        for _ in 0..100 {
            e.step();
        }
        assert!((e.x[1] - 5.0).abs() < 1e-6, "hover holds altitude: {}", e.x[1]);
        assert_eq!(e.time_usec, 1_000_000);
    }

    #[test]
    fn px4_api_sensors_go_through_the_models_and_the_truth_stays_exact() {
        let count = |px4: Px4Sim| {
            let x0 = State::new(1.0, 5.0, 0.1, 0.5, 0.2, 0.3);
            let mut e = Emulator::new(EmulatorConfig { x0, px4: Some(px4), ..Default::default() });
            let (mut sensor, mut gps, mut exact_imu) = (0, 0, 0);
            for _ in 0..100 {
                let mut out = Vec::new();
                e.px4_messages(&mut out);
                let (acc, g) = (e.acceleration(), e.cfg.params.gravity);
                for m in &out {
                    match m {
                        MavMessage::HIL_SENSOR(s) => {
                            sensor += 1;
                            let want = crate::px4sim::hil_sensor(&e.x, acc, g, &px4.origin, e.time_usec);
                            exact_imu += (s.ygyro == want.ygyro && s.zacc == want.zacc) as usize;
                        }
                        MavMessage::HIL_GPS(_) => gps += 1,
                        MavMessage::HIL_STATE_QUATERNION(h) => {
                            let want = crate::px4sim::hil_state_quaternion(&e.x, acc, g, &px4.origin, e.time_usec);
                            assert_eq!(*h, want, "ground truth is exact");
                        }
                        _ => {}
                    }
                }
                e.step();
            }
            (sensor, gps, exact_imu)
        };
        // PX4's models: GPS at 5 Hz, the IMU noisy
        let (sensor, gps, exact) = count(Px4Sim::default());
        assert_eq!((sensor, gps), (100, 5));
        assert_eq!(exact, 0, "every IMU reading has noise");
        // the ideal sensors: as before issue 23
        let (sensor, gps, exact) = count(Px4Sim { sensors: SensorConfig::ideal(), ..Default::default() });
        assert_eq!((sensor, gps, exact), (100, 10, 100));
    }
}
