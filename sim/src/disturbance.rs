//! Disturbances acting on the plant (wind, gusts) and noise on what it
//! reports, all reproducible from a seed.

use crate::model::{External, State};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Standard deviations of the measurement noise, per state component group.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NoiseStd {
    /// x, y (m)
    pub position: f64,
    /// θ (rad)
    pub angle: f64,
    /// ẋ, ẏ (m/s)
    pub velocity: f64,
    /// θ̇ (rad/s)
    pub rate: f64,
}

impl NoiseStd {
    /// The project's reference noise level: 0.01 m, 0.01 rad, 0.05 m/s, 0.05 rad/s.
    pub const REFERENCE: NoiseStd = NoiseStd { position: 0.01, angle: 0.01, velocity: 0.05, rate: 0.05 };

    pub fn is_zero(&self) -> bool {
        self.position == 0.0 && self.angle == 0.0 && self.velocity == 0.0 && self.rate == 0.0
    }

    /// Parse `P,TH,V,W` or a single `S` (all four equal to S).
    pub fn parse(s: &str) -> Result<Self, String> {
        let v: Result<Vec<f64>, _> = s.split(',').map(|p| p.trim().parse::<f64>()).collect();
        let v = v.map_err(|e| format!("noise `{s}`: {e}"))?;
        if v.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(format!("noise `{s}`: standard deviations must be finite and >= 0"));
        }
        match v.as_slice() {
            [a] => Ok(NoiseStd { position: *a, angle: *a, velocity: *a, rate: *a }),
            [p, th, vv, w] => Ok(NoiseStd { position: *p, angle: *th, velocity: *vv, rate: *w }),
            _ => Err(format!("noise `{s}`: expected S or P,THETA,V,OMEGA")),
        }
    }
}

/// Constant wind plus a sinusoidal gust along the wind's direction (or +x when
/// there is no mean wind).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wind {
    /// Mean force (N), planar frame.
    pub force: [f64; 2],
    /// Gust amplitude (N).
    pub gust_amplitude: f64,
    /// Gust period (s); no gust when <= 0.
    pub gust_period: f64,
}

impl Wind {
    pub fn at(&self, t: f64) -> External {
        let mut fx = self.force[0];
        let mut fy = self.force[1];
        if self.gust_period > 0.0 && self.gust_amplitude != 0.0 {
            let n = (fx * fx + fy * fy).sqrt();
            let (dx, dy) = if n > 0.0 { (fx / n, fy / n) } else { (1.0, 0.0) };
            let g = self.gust_amplitude * (2.0 * std::f64::consts::PI * t / self.gust_period).sin();
            fx += g * dx;
            fy += g * dy;
        }
        External { force_x: fx, force_y: fy, torque: 0.0 }
    }
}

/// Gaussian measurement noise from a seeded generator.
#[derive(Debug, Clone)]
pub struct Noise {
    pub std: NoiseStd,
    rng: ChaCha8Rng,
}

impl Noise {
    pub fn new(std: NoiseStd, seed: u64) -> Self {
        Self { std, rng: ChaCha8Rng::seed_from_u64(seed) }
    }

    /// The measured state: `x` plus noise (unchanged when all stds are 0).
    pub fn measure(&mut self, x: &State) -> State {
        if self.std.is_zero() {
            return *x;
        }
        let s =
            [self.std.position, self.std.position, self.std.angle, self.std.velocity, self.std.velocity, self.std.rate];
        let mut y = *x;
        for i in 0..6 {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            y[i] += s[i] * n;
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_reproducible_and_zero_when_off() {
        let x = State::new(1.0, 2.0, 0.1, 0.0, 0.0, 0.0);
        let mut a = Noise::new(NoiseStd::REFERENCE, 7);
        let mut b = Noise::new(NoiseStd::REFERENCE, 7);
        assert_eq!(a.measure(&x), b.measure(&x));
        assert_ne!(a.measure(&x), x);
        let mut off = Noise::new(NoiseStd::default(), 7);
        assert_eq!(off.measure(&x), x);
    }

    #[test]
    fn noise_parse() {
        assert_eq!(NoiseStd::parse("0.01,0.01,0.05,0.05").unwrap(), NoiseStd::REFERENCE);
        assert!(NoiseStd::parse("1,2").is_err());
        assert!(NoiseStd::parse("-1").is_err());
        assert!(NoiseStd::parse("nan").is_err());
    }

    #[test]
    fn gust_follows_wind_direction() {
        let w = Wind { force: [0.0, 2.0], gust_amplitude: 1.0, gust_period: 4.0 };
        let e = w.at(1.0);
        assert!((e.force_x).abs() < 1e-12 && (e.force_y - 3.0).abs() < 1e-12);
    }
}
