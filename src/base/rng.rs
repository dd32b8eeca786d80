//! Seeded random numbers for every stochastic stage: one generator, so a seed means the same
//! thing everywhere and results do not depend on a crate's version.
//!
//! Invariant: a generator's sequence depends only on its seed. Stages derive one generator per
//! independent piece of work (per IK seed, per trajectory seed) with [`Rng::derive`], so results
//! do not depend on the order work is scheduled in or the thread count.

/// A xorshift64 generator.
#[derive(Clone, Debug)]
pub struct Rng(pub(crate) u64);

impl Rng {
    /// A generator for `(seed, stream)`, mixed by splitmix64 so nearby inputs give unrelated
    /// sequences.
    pub fn derive(seed: u64, stream: u64) -> Rng {
        let mut z = seed ^ stream.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        Rng(z | 1)
    }

    /// Uniform in [0, 1).
    pub(crate) fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.next_f64().max(1e-300);
        let v = self.next_f64();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn draws(mut r: Rng, n: usize) -> Vec<f64> {
        (0..n).map(|_| r.next_f64()).collect()
    }

    /// Pearson correlation of two equally long samples.
    fn correlation(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
        let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
        let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
        cov / (va * vb).sqrt()
    }

    #[test]
    fn a_sequence_depends_only_on_seed_and_stream() {
        assert_eq!(draws(Rng::derive(7, 3), 100), draws(Rng::derive(7, 3), 100));
        assert_ne!(draws(Rng::derive(7, 3), 4), draws(Rng::derive(7, 4), 4));
        assert_ne!(draws(Rng::derive(7, 3), 4), draws(Rng::derive(8, 3), 4));
        // Seed 0 and stream 0 still give a working generator (xorshift's state must not be 0).
        assert!(draws(Rng::derive(0, 0), 10).iter().any(|x| *x > 0.0));
    }

    #[test]
    fn neighbouring_streams_and_seeds_are_independent() {
        const N: usize = 20_000;
        // |r| of independent samples of N is about 1/sqrt(N) = 0.007; 0.03 is over four sigma.
        for k in 0..16u64 {
            let a = draws(Rng::derive(42, k), N);
            let b = draws(Rng::derive(42, k + 1), N);
            let c = draws(Rng::derive(42 + 1, k), N);
            assert!(correlation(&a, &b).abs() < 0.03, "streams {k} and {}: {}", k + 1, correlation(&a, &b));
            assert!(correlation(&a, &c).abs() < 0.03, "seeds 42 and 43, stream {k}: {}", correlation(&a, &c));
            // And within a stream, one draw does not predict the next.
            assert!(correlation(&a[..N - 1], &a[1..]).abs() < 0.03, "stream {k} lag 1");
        }
    }

    #[test]
    fn uniform_and_normal_have_their_moments() {
        let mut r = Rng::derive(5, 0);
        let u: Vec<f64> = (0..100_000).map(|_| r.uniform(-1.0, 3.0)).collect();
        assert!(u.iter().all(|x| (-1.0..3.0).contains(x)));
        let mean = u.iter().sum::<f64>() / u.len() as f64;
        let var = u.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / u.len() as f64;
        assert!((mean - 1.0).abs() < 0.02 && (var - 16.0 / 12.0).abs() < 0.02, "{mean} {var}");
        let z: Vec<f64> = (0..100_000).map(|_| r.normal()).collect();
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        let var = z.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / z.len() as f64;
        let tail = z.iter().filter(|x| x.abs() > 1.96).count() as f64 / z.len() as f64;
        assert!(mean.abs() < 0.02 && (var - 1.0).abs() < 0.02 && (tail - 0.05).abs() < 0.005, "{mean} {var} {tail}");
    }
}
