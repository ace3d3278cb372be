//! The IMU's health as PX4's sensor voting judges it (PX4-Autopilot
//! `src/modules/sensors/data_validator/DataValidator.cpp`): a sensor whose
//! every axis repeats the same value [`VALUE_EQUAL_COUNT`] samples running
//! is STALE (a real MEMS sensor never does: its noise alone changes the
//! last bit), one that gives no sample for [`IMU_TIMEOUT_US`] is TIMEOUT.
//! Pure: time is the samples' plant time.
//!
//! The caller counts equal values only in the air: on the ground, at rest,
//! an ideal simulated sensor (`planar-sim --no-imu-noise`) repeats its
//! values exactly, and a stale verdict there would be a false alarm.
//! What a failure does (PX4: the attitude and the rates are invalid, no
//! mode can fly, the failsafe's last fallback is flight termination) is the
//! vehicle's (`src/vehicle/nav.rs`).

/// DataValidator's VALUE_EQUAL_COUNT_DEFAULT: equal samples in a row that
/// make a sensor stale.
pub const VALUE_EQUAL_COUNT: u32 = 100;

/// Plant time without an IMU sample (µs) after which the IMU has timed out.
/// DataValidator's timeout is 20 ms for IMUs sampled at 1 kHz and more;
/// at this vehicle's 100–250 Hz that is 2–5 samples, so ten at 100 Hz.
pub const IMU_TIMEOUT_US: u64 = 100_000;

/// Which way the IMU failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuFault {
    GyroStale,
    AccelStale,
    Timeout,
}

impl ImuFault {
    /// PX4's text for it (voted_sensors_update.cpp: "%s #%i fail: …!").
    pub fn text(self) -> &'static str {
        match self {
            ImuFault::GyroStale => "Gyro #0 fail: STALE!",
            ImuFault::AccelStale => "Accel #0 fail: STALE!",
            ImuFault::Timeout => "Gyro #0 fail: TIMEOUT!",
        }
    }
}

/// A change of the IMU's health.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuChange {
    Failed(ImuFault),
    Recovered,
}

/// The running check of one IMU.
#[derive(Debug, Clone, Default)]
pub struct ImuCheck {
    gyro: Equal,
    accel: Equal,
    last_sample_usec: Option<u64>,
    fault: Option<ImuFault>,
}

/// Bit patterns of the last value and how many samples in a row had them.
#[derive(Debug, Clone, Default)]
struct Equal {
    last: Option<[u32; 3]>,
    count: u32,
}

impl Equal {
    fn push(&mut self, v: [f32; 3]) -> u32 {
        let bits = v.map(f32::to_bits);
        if self.last == Some(bits) {
            self.count = self.count.saturating_add(1);
        } else {
            self.last = Some(bits);
            self.count = 1;
        }
        self.count
    }
}

impl ImuCheck {
    /// A HIL_SENSOR at plant time `t_usec`: its IMU reading (gyro, accel;
    /// each three axes as sent) when it has one that was taken, else `None`;
    /// `count_equal` whether equal values count (the vehicle is in the air).
    /// Returns the health's change, if any.
    pub fn observe(
        &mut self,
        t_usec: u64,
        reading: Option<([f32; 3], [f32; 3])>,
        count_equal: bool,
    ) -> Option<ImuChange> {
        let now = match reading {
            Some((gyro, accel)) => {
                self.last_sample_usec = Some(t_usec);
                let (g, a) = (self.gyro.push(gyro), self.accel.push(accel));
                if !count_equal {
                    self.gyro.count = self.gyro.count.min(1);
                    self.accel.count = self.accel.count.min(1);
                    None
                } else if g >= VALUE_EQUAL_COUNT {
                    Some(ImuFault::GyroStale)
                } else if a >= VALUE_EQUAL_COUNT {
                    Some(ImuFault::AccelStale)
                } else {
                    None
                }
            }
            None => match self.last_sample_usec {
                Some(t0) if t_usec.saturating_sub(t0) >= IMU_TIMEOUT_US => Some(ImuFault::Timeout),
                // no sample yet (nothing to time out), or not for long:
                // the health stays what it was
                _ => self.fault,
            },
        };
        match (self.fault, now) {
            (None, Some(f)) => {
                self.fault = Some(f);
                Some(ImuChange::Failed(f))
            }
            (Some(_), None) => {
                self.fault = None;
                Some(ImuChange::Recovered)
            }
            (Some(a), Some(b)) if a != b => {
                self.fault = Some(b);
                Some(ImuChange::Failed(b))
            }
            _ => None,
        }
    }

    /// The IMU's fault now.
    pub fn fault(&self) -> Option<ImuFault> {
        self.fault
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noisy(k: u32) -> [f32; 3] {
        [1e-4 * (k % 7) as f32, 0.01 + 1e-5 * (k % 5) as f32, -1e-4 * (k % 3) as f32]
    }

    #[test]
    fn a_gyro_that_repeats_itself_100_times_in_the_air_is_stale() {
        let mut c = ImuCheck::default();
        let acc = |k: u32| [0.1 * (k % 3) as f32, 0.0, -9.8];
        for k in 0..500 {
            assert_eq!(c.observe(k as u64 * 10_000, Some((noisy(k), acc(k))), true), None, "sample {k}");
        }
        let stuck = noisy(500);
        let mut failed_at = None;
        for k in 500..700 {
            if let Some(ch) = c.observe(k as u64 * 10_000, Some((stuck, acc(k))), true) {
                assert_eq!(ch, ImuChange::Failed(ImuFault::GyroStale));
                failed_at.get_or_insert(k);
            }
        }
        // the 100th equal sample
        assert_eq!(failed_at, Some(599));
        assert_eq!(c.fault(), Some(ImuFault::GyroStale));
        // it moves again: recovered
        assert_eq!(c.observe(7_000_000, Some((noisy(1), acc(1))), true), Some(ImuChange::Recovered));
        assert_eq!(ImuFault::GyroStale.text(), "Gyro #0 fail: STALE!");
    }

    #[test]
    fn equal_values_on_the_ground_are_no_fault() {
        let mut c = ImuCheck::default();
        for k in 0..1000 {
            assert_eq!(c.observe(k * 10_000, Some(([0.0; 3], [0.0, 0.0, -9.81])), false), None);
        }
        // taking off: counting starts from there
        for k in 1000..1098 {
            assert_eq!(c.observe(k * 10_000, Some(([0.0; 3], [0.0, 0.0, -9.81])), true), None, "{k}");
        }
        assert_eq!(
            c.observe(1098 * 10_000, Some(([0.0; 3], [0.0, 0.0, -9.81])), true),
            Some(ImuChange::Failed(ImuFault::GyroStale))
        );
    }

    #[test]
    fn a_stuck_accelerometer_is_stale_too() {
        let mut c = ImuCheck::default();
        let mut got = None;
        for k in 0..150u32 {
            got = got.or(c.observe(k as u64 * 4_000, Some((noisy(k), [0.5, 0.0, -9.8])), true));
        }
        assert_eq!(got, Some(ImuChange::Failed(ImuFault::AccelStale)));
    }

    #[test]
    fn sensor_steps_without_an_imu_sample_time_out_after_100_ms() {
        let mut c = ImuCheck::default();
        // none yet: nothing to time out
        assert_eq!(c.observe(0, None, true), None);
        assert_eq!(c.observe(0, Some((noisy(0), [0.0, 0.0, -9.8])), true), None);
        for k in 1..10 {
            assert_eq!(c.observe(k * 10_000, None, true), None, "{k}");
        }
        assert_eq!(c.observe(100_000, None, true), Some(ImuChange::Failed(ImuFault::Timeout)));
        assert_eq!(c.observe(110_000, None, false), None, "still out");
        assert_eq!(c.fault(), Some(ImuFault::Timeout));
        assert_eq!(c.observe(120_000, Some((noisy(3), [0.0, 0.0, -9.8])), true), Some(ImuChange::Recovered));
    }
}
