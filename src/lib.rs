//! planar-offboard: a MAVLink offboard controller for a planar quadrotor,
//! built on the cascaded CLF-QP controller of the paper in `shared/seed/`
//! with the corrections of its ERRATA.
//!
//! The core ([`control`], [`reference`], [`config`], [`analysis`]) is pure:
//! no sockets, no clocks.

pub mod analysis;
pub mod config;
pub mod control;
pub mod daemon;
pub mod demo;
pub mod flights;
pub mod gcs;
pub mod links;
pub mod reference;
pub mod ulog;
pub mod ulog_writer;
// SET_MODE and GET_HOME_POSITION are deprecated but still sent by the tools we serve.
#[allow(deprecated)]
pub mod vehicle;

pub use planar_sim as sim;
