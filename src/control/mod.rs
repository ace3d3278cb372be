//! The cascaded CLF-QP controller (pure: no I/O, no clocks).
//!
//! ```text
//! state, reference ──▶ PositionClf ──▶ position QP ──▶ virtual force f
//!        f + [0, m g] = thrust vector T ──▶ F_c, θ_c (tilt limit, T_y floor)
//!        θ_c, θ̇_c, θ̈_c ──▶ OrientationClf ──▶ orientation QP ──▶ (F, M)
//! ```

pub mod barrier;
pub mod cascade;
pub mod clf;
pub mod estimator;
pub mod kalman;
pub mod nav;
pub mod qp;
pub mod recovery;
pub mod step;

pub use cascade::{Cascade, Command, Pieces, SolverKind, SwitchRule};
pub use clf::{ClfRow, OrientationClf, PositionClf};
pub use step::ControlStep;
