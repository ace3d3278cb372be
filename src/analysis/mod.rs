//! The paper's experiments and their analysis: closed-loop simulation
//! ([`sim`]), scenarios and metrics ([`experiment`]), Lyapunov exponents
//! ([`lyapunov`]) and output files ([`report`]).

pub mod experiment;
pub mod lyapunov;
pub mod report;
pub mod sim;
