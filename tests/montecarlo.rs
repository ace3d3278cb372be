//! `experiment montecarlo` (issue 12): 200 flights from random starts on
//! random plants (mass, inertia ±30 %, delay 0–20 ms, rotor lag 0–30 ms,
//! wind ≤ 1 N, noise on or off) all succeed with the default config, but
//! for starts from which no vehicle could keep off the ground.

use planar_offboard::analysis::montecarlo::{run, summarize, CaseBox, Failure};
use planar_offboard::config::Config;

#[test]
fn two_hundred_random_flights_all_succeed() {
    let config = Config::default();
    let b = CaseBox::default();
    let flights = run(200, 1, &b, &config, &|| {});
    let s = summarize(&flights, 1, &b, &config.model);
    for f in flights.iter().filter(|f| f.failure.is_some()) {
        println!("{f:?}");
    }
    let unavoidable: Vec<_> = flights
        .iter()
        .filter(|f| f.failure == Some(Failure::Ground) && f.case.ground_unavoidable(&config.model))
        .collect();
    assert_eq!(s.successes + unavoidable.len(), 200, "{s:?}");
    // the bound is only a bound if no flight it calls hopeless succeeded
    for f in flights.iter().filter(|f| f.case.ground_unavoidable(&config.model)) {
        assert_eq!(f.failure, Some(Failure::Ground), "{f:?}");
    }
    assert_eq!(s.failures_input_limit, 0);
    assert_eq!(s.fallbacks, 0);
    // the draw really was wide: tilts past the limit, plants far off the model
    assert!(s.peak_tilt_percentiles_rad[3] > 1.0, "{s:?}");
    assert!(flights.iter().any(|f| f.case.mass_factor < 0.75) && flights.iter().any(|f| f.case.motor_tau > 0.025));
    // and the same seed draws the same flights
    let again = run(5, 1, &b, &config, &|| {});
    assert_eq!(again[..], flights[..5]);
}
