//! The paper's experiments and their analysis: closed-loop simulation
//! ([`sim`]), scenarios and metrics ([`experiment`]), Lyapunov exponents
//! ([`lyapunov`]), Monte Carlo over random starts and plants
//! ([`montecarlo`]) in shards that merge ([`shard`]) with exact binomial
//! intervals ([`interval`]), and output files ([`report`]).

pub mod experiment;
pub mod interval;
pub mod lyapunov;
pub mod montecarlo;
pub mod nav_bench;
pub mod report;
pub mod shard;
pub mod sim;
