//! `planar-sim`: the planar quadrotor as a plant.
//!
//! * [`model`]: parameters, state, the dynamics of `../shared/seed/ERRATA.md` and
//!   their control-affine form `ẋ = f(x) + g(x) u`.
//! * [`integrate`]: Dormand–Prince 5(4), fixed step (control held over the step)
//!   and adaptive with error control.
//! * [`disturbance`]: wind, gusts and measurement noise, all from a seed.
//! * [`ned`]: the one place where planar ↔ NED and the actuator
//!   normalisation live (`docs/CONVENTIONS.md`).
//! * [`wire`]: the MAVLink codec and the link address syntax.
//! * [`realism`]: the plant off the controller's model (mass, inertia),
//!   the measurement delay and rotor lag (issue 12); ideal by default.
//! * [`sensors`]: the IMU, GPS and barometer models of PX4's gazebo-classic
//!   simulators (noise, bias, drift, delay, rates, faults), seeded.
//! * [`px4sim`]: PX4's simulator API messages and their decoders.
//! * [`signing`]: MAVLink 2 message signing (key file, incoming check,
//!   outgoing signature, SETUP_SIGNING rules), with the time passed in.
//!
//! Those are pure: no sockets, no clocks. The I/O shell is here too, because
//! both binaries use it: [`link`] (UDP and serial links), [`emulator`]
//! (the pure `Emulator` and `serve`, its lockstep / real-time loop), and
//! [`cli`] (what both command lines share).

pub mod cli;
pub mod disturbance;
pub mod emulator;
pub mod integrate;
pub mod link;
pub mod model;
pub mod motors;
pub mod ned;
pub mod px4sim;
pub mod realism;
pub mod sensors;
pub mod signing;
pub mod wire;

pub use integrate::{Adaptive, AdaptiveStats, DormandPrince, IntegrateError};
pub use model::{Input, ModelError, PlanarParams, Plant, RotorThrusts, State};
