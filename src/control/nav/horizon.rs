//! Fixed-capacity ring buffers for the fused-time horizon (allocation-free).
//!
//! The navigation filter keeps its buffers in these: the IMU samples
//! between the delayed horizon and now, the GNSS fixes and baro samples
//! waiting for the horizon to reach their time, the output predictor's
//! states over the same span (EKF2's `RingBuffer<imuSample>`,
//! `_gps_buffer`, `_baro_buffer`, `_output_buffer`), and the events for the
//! caller. A full ring drops its oldest element on a push, and says so.

/// A FIFO of at most `N` copies of `T` in an array.
#[derive(Debug, Clone, Copy)]
pub struct Ring<T: Copy + Default, const N: usize> {
    buf: [T; N],
    head: usize,
    len: usize,
}

impl<T: Copy + Default, const N: usize> Default for Ring<T, N> {
    fn default() -> Self {
        Self { buf: [T::default(); N], head: 0, len: 0 }
    }
}

impl<T: Copy + Default, const N: usize> Ring<T, N> {
    pub const CAPACITY: usize = N;

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// Appends `v` as the newest; returns the oldest element if it had to
    /// make room for it.
    pub fn push(&mut self, v: T) -> Option<T> {
        let dropped = if self.len == N { self.pop() } else { None };
        self.buf[(self.head + self.len) % N] = v;
        self.len += 1;
        dropped
    }

    /// Removes and returns the oldest element.
    pub fn pop(&mut self) -> Option<T> {
        (self.len > 0).then(|| {
            let v = self.buf[self.head];
            self.head = (self.head + 1) % N;
            self.len -= 1;
            v
        })
    }

    pub fn oldest(&self) -> Option<&T> {
        (self.len > 0).then(|| &self.buf[self.head])
    }

    pub fn newest(&self) -> Option<&T> {
        (self.len > 0).then(|| &self.buf[(self.head + self.len - 1) % N])
    }

    /// The `i`-th oldest element.
    pub fn get(&self, i: usize) -> Option<&T> {
        (i < self.len).then(|| &self.buf[(self.head + i) % N])
    }

    /// Applies `f` to every element, oldest first.
    pub fn for_each_mut(&mut self, mut f: impl FnMut(&mut T)) {
        for i in 0..self.len {
            f(&mut self.buf[(self.head + i) % N]);
        }
    }

    /// Inserts `v` keeping the ring sorted by `key` (oldest first), for
    /// measurements that arrive out of order; drops the oldest when full.
    pub fn insert_sorted(&mut self, v: T, key: impl Fn(&T) -> u64) -> Option<T> {
        let dropped = if self.len == N { self.pop() } else { None };
        let k = key(&v);
        let mut i = self.len;
        // shift newer elements one place toward the tail
        while i > 0 && key(&self.buf[(self.head + i - 1) % N]) > k {
            self.buf[(self.head + i) % N] = self.buf[(self.head + i - 1) % N];
            i -= 1;
        }
        self.buf[(self.head + i) % N] = v;
        self.len += 1;
        dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_drops_its_oldest() {
        let mut r: Ring<u32, 3> = Ring::default();
        for v in 1..=3 {
            assert_eq!(r.push(v), None);
        }
        assert_eq!(r.push(4), Some(1));
        assert_eq!((r.oldest(), r.newest(), r.len()), (Some(&2), Some(&4), 3));
        assert_eq!(r.pop(), Some(2));
        assert_eq!(r.get(1), Some(&4));
        r.for_each_mut(|v| *v *= 10);
        assert_eq!((r.pop(), r.pop(), r.pop()), (Some(30), Some(40), None));
    }

    #[test]
    fn insertion_keeps_time_order() {
        let mut r: Ring<u64, 4> = Ring::default();
        for v in [10, 30, 20, 5] {
            r.insert_sorted(v, |x| *x);
        }
        assert_eq!([r.get(0), r.get(1), r.get(2), r.get(3)], [Some(&5), Some(&10), Some(&20), Some(&30)]);
        // full: the oldest goes first, then the new one is placed
        assert_eq!(r.insert_sorted(25, |x| *x), Some(5));
        assert_eq!([r.get(0), r.get(1), r.get(2), r.get(3)], [Some(&10), Some(&20), Some(&25), Some(&30)]);
    }
}
