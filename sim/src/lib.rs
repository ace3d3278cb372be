//! `planar-sim`: the planar quadrotor as a plant.
//!
//! * [`model`]: parameters, state, the dynamics of `../shared/seed/ERRATA.md` and
//!   their control-affine form `ẋ = f(x) + g(x) u`.
//! * [`integrate`]: Dormand–Prince 5(4), fixed step (control held over the step)
//!   and adaptive with error control.
//! * [`disturbance`]: wind, gusts and measurement noise, all from a seed.
//!
//! Everything here is pure: no sockets, no clocks. The MAVLink emulator shell
//! lives in the binary.

pub mod disturbance;
pub mod emulator;
pub mod integrate;
pub mod link;
pub mod model;
pub mod ned;
pub mod wire;

pub use integrate::{Adaptive, AdaptiveStats, DormandPrince, IntegrateError};
pub use model::{Input, ModelError, PlanarParams, Plant, RotorThrusts, State};
