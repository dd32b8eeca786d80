//! Feature statistics as LeRobot v3.0 (0.4.4) computes and aggregates them, so that an export's
//! `meta/episodes` `stats/<feature>/<stat>` columns and `meta/stats.json` are what LeRobot's own
//! recorder would have written, and so that its tools (`lerobot-edit-dataset`, which
//! re-aggregates the per-episode columns) keep them.
//!
//! Per episode ([`Stats::of`]): per dimension min, max, mean, population std from the mean of
//! squares (`sqrt(max(0, E[x^2] - E[x]^2))`), count, and the 1/10/50/90/99 % quantiles from a
//! 5,000-bin histogram between `min - 1e-10` and `max + 1e-10`, interpolated linearly within the
//! bin that reaches `q * count` (LeRobot's `RunningQuantileStats`); an episode of one frame has
//! its quantiles equal to its mean. Across episodes ([`Aggregate`]): min of mins, max of maxes,
//! the count-weighted mean, the pooled variance `sum c (var + (mean - M)^2) / C`, and the
//! count-weighted mean of each quantile (LeRobot's `aggregate_stats`, which its recorder applies
//! episode by episode). LeRobot computes in float32 where the data are float32; this module in
//! float64 over the same float32 values.

use serde_json::{Value, json};

/// Quantile names and levels, in LeRobot's order.
pub(crate) const QUANTILES: [(&str, f64); 5] =
    [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)];
/// Statistic names in the order LeRobot's dictionaries hold them.
pub(crate) const NAMES: [&str; 10] = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"];
const BINS: usize = 5000;

/// One feature's statistics over some frames, per dimension.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct Stats {
    pub(crate) min: Vec<f64>,
    pub(crate) max: Vec<f64>,
    pub(crate) mean: Vec<f64>,
    pub(crate) std: Vec<f64>,
    pub(crate) count: u64,
    /// Per entry of [`QUANTILES`], per dimension.
    pub(crate) q: [Vec<f64>; 5],
}

impl Stats {
    /// Over `values`, row-major rows of `d` values (a feature of shape `[d]`): one episode.
    pub(crate) fn of(values: &[f64], d: usize) -> Stats {
        let rows = values.len().checked_div(d).unwrap_or(0);
        Stats::of_columns((0..d).map(|j| values.iter().skip(j).step_by(d.max(1)).copied()), rows as u64)
    }

    /// Over columns of equally many values (one per dimension), `count` being what LeRobot
    /// counts: frames, or for images the sampled images (not their pixels).
    pub(crate) fn of_columns<I>(columns: impl IntoIterator<Item = I>, count: u64) -> Stats
    where
        I: Iterator<Item = f64> + Clone,
    {
        let mut s =
            Stats { min: Vec::new(), max: Vec::new(), mean: Vec::new(), std: Vec::new(), count, q: Default::default() };
        for col in columns {
            let mut h = Histogram::default();
            let (lo, hi, n) =
                col.clone().fold((f64::INFINITY, f64::NEG_INFINITY, 0u64), |(a, b, n), v| (a.min(v), b.max(v), n + 1));
            let mean = col.clone().sum::<f64>() / n as f64;
            let (std, q) = if n < 2 {
                let var = col.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
                (var.sqrt(), [mean; 5])
            } else {
                let mean_sq = col.clone().map(|v| v * v).sum::<f64>() / n as f64;
                // The histogram's quantiles, found from the values' sorted bins instead of
                // 5,000 counters (the same numbers, for an episode's few hundred values).
                h.first = lo - 1e-10;
                h.last = hi + 1e-10;
                let mut bins: Vec<usize> = col.map(|v| h.bin(v)).collect();
                bins.sort_unstable();
                ((mean_sq - mean * mean).max(0.0).sqrt(), h.quantiles_of_bins(&bins))
            };
            s.min.push(lo);
            s.max.push(hi);
            s.mean.push(mean);
            s.std.push(std);
            for (k, v) in q.into_iter().enumerate() {
                s.q[k].push(v);
            }
        }
        s
    }

    /// Every statistic but `count` times `f` (LeRobot's images: computed on 0..255, kept in [0, 1]).
    pub(crate) fn scaled(mut self, f: f64) -> Stats {
        for v in [&mut self.min, &mut self.max, &mut self.mean, &mut self.std].into_iter().chain(self.q.iter_mut()) {
            v.iter_mut().for_each(|x| *x *= f);
        }
        self
    }

    /// The statistic `name` (one of [`NAMES`] other than `count`), per dimension.
    pub(crate) fn get(&self, name: &str) -> &[f64] {
        match name {
            "min" => &self.min,
            "max" => &self.max,
            "mean" => &self.mean,
            "std" => &self.std,
            q => QUANTILES.iter().position(|(n, _)| *n == q).map_or(&[][..], |k| &self.q[k]),
        }
    }

    /// `{min, max, mean, std, count, q01, ..., q99}` as `meta/stats.json` holds a feature's:
    /// lists per dimension, `count` a list of one; an image's values shaped `(channels, 1, 1)`.
    pub(crate) fn to_json(&self, image: bool) -> Value {
        let mut m = serde_json::Map::new();
        for name in NAMES {
            let v = if name == "count" {
                json!([self.count])
            } else if image {
                json!(self.get(name).iter().map(|x| json!([[x]])).collect::<Vec<_>>())
            } else {
                json!(self.get(name))
            };
            m.insert(name.into(), v);
        }
        Value::Object(m)
    }
}

/// One dimension's histogram of [`BINS`] equal bins between `first` and `last`: a value `v`
/// counts in the bin `[edge(i), edge(i + 1))`, the last bin closed.
#[derive(Clone, Debug, Default)]
struct Histogram {
    first: f64,
    last: f64,
    counts: Vec<u64>,
}

impl Histogram {
    /// Empty, spanning `lo - pad` to `hi + pad`.
    fn reset(&mut self, lo: f64, hi: f64, pad: f64) {
        (self.first, self.last) = (lo - pad, hi + pad);
        self.counts = vec![0; BINS];
    }

    fn edge(&self, i: usize) -> f64 {
        if i == BINS { self.last } else { self.first + i as f64 * ((self.last - self.first) / BINS as f64) }
    }

    fn add(&mut self, v: f64) {
        let i = self.bin(v);
        self.counts[i] += 1;
    }

    /// The bin holding `v`.
    fn bin(&self, v: f64) -> usize {
        let step = (self.last - self.first) / BINS as f64;
        let mut i = (((v - self.first) / step).floor().max(0.0) as usize).min(BINS - 1);
        while i > 0 && v < self.edge(i) {
            i -= 1;
        }
        while i < BINS - 1 && v >= self.edge(i + 1) {
            i += 1;
        }
        i
    }

    /// [`Histogram::quantiles`] of values whose bins are `bins`, sorted: the cumulative count
    /// first reaches `q * n` in the bin of the `ceil(q * n)`th value.
    fn quantiles_of_bins(&self, bins: &[usize]) -> [f64; 5] {
        let n = bins.len() as f64;
        QUANTILES.map(|(_, q)| {
            let target = q * n;
            let k = target.ceil() as usize;
            if k == 0 || bins[k.min(bins.len()) - 1] == 0 {
                return self.edge(0);
            }
            let idx = bins[k.min(bins.len()) - 1];
            let before = bins.partition_point(|&b| b < idx) as f64;
            let in_bin = bins.partition_point(|&b| b <= idx) as f64 - before;
            self.edge(idx) + (target - before) / in_bin * (self.edge(idx + 1) - self.edge(idx))
        })
    }

    /// Re-spans to `lo..hi` (padded by 1e-10 of the range), moving each old bin's count to the
    /// new bin below its centre (LeRobot's `_adjust_histograms`).
    fn respan(&mut self, lo: f64, hi: f64) {
        let old = std::mem::take(&mut self.counts);
        let centres: Vec<f64> = (0..BINS).map(|i| (self.edge(i) + self.edge(i + 1)) / 2.0).collect();
        // A dimension that stays constant keeps the first span's padding (LeRobot's would be
        // zero wide, every edge equal).
        self.reset(lo, hi, if hi > lo { (hi - lo) * 1e-10 } else { 1e-10 });
        for (c, n) in centres.into_iter().zip(old).filter(|(_, n)| *n > 0) {
            // The last edge below c (searchsorted left, minus one), within the bins.
            let step = (self.last - self.first) / BINS as f64;
            let mut i = ((c - self.first) / step).ceil().max(0.0) as usize;
            while i > 0 && self.edge(i.min(BINS)) >= c {
                i -= 1;
            }
            while i < BINS && self.edge(i + 1) < c {
                i += 1;
            }
            self.counts[i.min(BINS - 1)] += n;
        }
    }

    /// The quantiles of [`QUANTILES`] of the `n` values counted: where the cumulative count
    /// reaches `q * n`, linear within that bin.
    fn quantiles(&self, n: u64) -> [f64; 5] {
        let mut cum = Vec::with_capacity(BINS);
        let mut total = 0u64;
        for h in &self.counts {
            total += h;
            cum.push(total as f64);
        }
        QUANTILES.map(|(_, q)| {
            let target = q * n as f64;
            let idx = cum.partition_point(|&c| c < target);
            if idx == 0 {
                return self.edge(0);
            }
            if idx >= BINS {
                return self.edge(BINS);
            }
            let before = cum[idx - 1];
            let in_bin = cum[idx] - before;
            if in_bin == 0.0 {
                return self.edge(idx);
            }
            self.edge(idx) + (target - before) / in_bin * (self.edge(idx + 1) - self.edge(idx))
        })
    }
}

/// LeRobot's `RunningQuantileStats`: a feature's statistics over batches of frames (here an
/// episode at a time), the histograms re-spanned whenever the range grows.
#[derive(Clone, Debug, Default)]
pub(crate) struct Running {
    count: u64,
    mean: Vec<f64>,
    mean_sq: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    hist: Vec<Histogram>,
}

impl Running {
    /// Adds `values`, row-major rows of `d` values.
    pub(crate) fn update(&mut self, values: &[f64], d: usize) {
        let rows = values.len().checked_div(d).unwrap_or(0);
        if rows == 0 {
            return;
        }
        let col = |j: usize| values.iter().skip(j).step_by(d).copied();
        let range = |j: usize| col(j).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        if self.count == 0 {
            (self.min, self.max) = (0..d).map(range).unzip();
            self.mean = vec![0.0; d];
            self.mean_sq = vec![0.0; d];
            self.hist = (0..d)
                .map(|j| {
                    let mut h = Histogram::default();
                    h.reset(self.min[j], self.max[j], 1e-10);
                    h
                })
                .collect();
        } else {
            let ranges: Vec<(f64, f64)> = (0..d.min(self.min.len())).map(range).collect();
            let grew = ranges.iter().enumerate().any(|(j, r)| r.0 < self.min[j] || r.1 > self.max[j]);
            for (j, r) in ranges.iter().enumerate() {
                self.min[j] = self.min[j].min(r.0);
                self.max[j] = self.max[j].max(r.1);
            }
            if grew {
                for (j, h) in self.hist.iter_mut().enumerate() {
                    h.respan(self.min[j], self.max[j]);
                }
            }
        }
        self.count += rows as u64;
        let w = rows as f64 / self.count as f64;
        for j in 0..self.mean.len().min(d) {
            let n = rows as f64;
            let (m, m2) = (col(j).sum::<f64>() / n, col(j).map(|v| v * v).sum::<f64>() / n);
            self.mean[j] += (m - self.mean[j]) * w;
            self.mean_sq[j] += (m2 - self.mean_sq[j]) * w;
            col(j).for_each(|v| self.hist[j].add(v));
        }
    }

    /// The statistics so far (`None` before any frame); of one frame, the quantiles are its
    /// value (LeRobot's basic statistics below two frames).
    pub(crate) fn finish(&self) -> Option<Stats> {
        if self.count == 0 {
            return None;
        }
        let std = self.mean_sq.iter().zip(&self.mean).map(|(m2, m)| (m2 - m * m).max(0.0).sqrt()).collect();
        let mut q: [Vec<f64>; 5] = Default::default();
        for (j, h) in self.hist.iter().enumerate() {
            let at = if self.count < 2 { [self.mean[j]; 5] } else { h.quantiles(self.count) };
            for (k, v) in at.into_iter().enumerate() {
                q[k].push(v);
            }
        }
        Some(Stats { min: self.min.clone(), max: self.max.clone(), mean: self.mean.clone(), std, count: self.count, q })
    }
}

/// Statistics over many episodes, added one at a time.
#[derive(Clone, Debug, Default)]
pub(crate) struct Aggregate {
    count: u64,
    min: Vec<f64>,
    max: Vec<f64>,
    /// Per dimension `sum c * mean`, `sum c * (var + mean^2)`, and per quantile `sum c * q`.
    sum_mean: Vec<f64>,
    sum_square: Vec<f64>,
    sum_q: [Vec<f64>; 5],
}

impl Aggregate {
    pub(crate) fn add(&mut self, s: &Stats) {
        let c = s.count as f64;
        if self.count == 0 {
            let d = s.mean.len();
            *self = Aggregate {
                count: 0,
                min: s.min.clone(),
                max: s.max.clone(),
                sum_mean: vec![0.0; d],
                sum_square: vec![0.0; d],
                sum_q: std::array::from_fn(|_| vec![0.0; d]),
            };
        }
        self.count += s.count;
        for j in 0..self.sum_mean.len().min(s.mean.len()) {
            self.min[j] = self.min[j].min(s.min[j]);
            self.max[j] = self.max[j].max(s.max[j]);
            self.sum_mean[j] += c * s.mean[j];
            self.sum_square[j] += c * (s.std[j] * s.std[j] + s.mean[j] * s.mean[j]);
            for k in 0..QUANTILES.len() {
                self.sum_q[k][j] += c * s.q[k][j];
            }
        }
    }

    /// The aggregate, or `None` before any episode.
    pub(crate) fn finish(&self) -> Option<Stats> {
        if self.count == 0 {
            return None;
        }
        let c = self.count as f64;
        let mean: Vec<f64> = self.sum_mean.iter().map(|s| s / c).collect();
        let std = self.sum_square.iter().zip(&mean).map(|(s, m)| (s / c - m * m).max(0.0).sqrt()).collect();
        Some(Stats {
            min: self.min.clone(),
            max: self.max.clone(),
            mean,
            std,
            count: self.count,
            q: std::array::from_fn(|k| self.sum_q[k].iter().map(|s| s / c).collect()),
        })
    }
}

/// LeRobot's statistics of an episode's colour images as its frames pass: about 100 frames
/// evenly spaced (all of a shorter episode; `len^0.75` of a longer one), each taken every
/// `w / 150`th pixel when 300 pixels or more across, per channel over every pixel, then divided
/// by 255 ([`ImageStats::offer`] each frame, [`ImageStats::finish`]).
pub(crate) struct ImageStats {
    /// The sampled frame indices, ascending (a frame may be sampled more than once).
    want: Vec<usize>,
    channels: [Vec<u8>; 3],
    count: u64,
}

impl ImageStats {
    /// For an episode of `len` frames.
    pub(crate) fn new(len: usize) -> ImageStats {
        let n = if len < 100 { len } else { ((len as f64).powf(0.75) as usize).clamp(100, 10_000) };
        let want = (0..n)
            .map(|i| if n < 2 { 0 } else { (i as f64 * (len - 1) as f64 / (n - 1) as f64).round_ties_even() as usize })
            .collect();
        ImageStats { want, channels: Default::default(), count: 0 }
    }

    /// Whether frame `t` is sampled.
    pub(crate) fn wants(&self, t: usize) -> bool {
        self.want.binary_search(&t).is_ok()
    }

    /// Frame `t`, `w` x `h` RGB (3 bytes a pixel, rows top to bottom); ignored unless sampled.
    pub(crate) fn offer(&mut self, t: usize, w: usize, h: usize, rgb: &[u8]) {
        let times = self.want.iter().filter(|&&k| k == t).count();
        if times == 0 || rgb.len() != w * h * 3 {
            return;
        }
        let step = if w.max(h) < 300 {
            1
        } else if w > h {
            w / 150
        } else {
            h / 150
        }
        .max(1);
        for _ in 0..times {
            for y in (0..h).step_by(step) {
                for x in (0..w).step_by(step) {
                    for (ch, out) in self.channels.iter_mut().enumerate() {
                        out.push(rgb[(y * w + x) * 3 + ch]);
                    }
                }
            }
            self.count += 1;
        }
    }

    pub(crate) fn finish(self) -> Stats {
        Stats::of_columns(self.channels.iter().map(|c| c.iter().map(|&v| v as f64)), self.count).scaled(1.0 / 255.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_statistics_sample_frames_as_lerobot_does() {
        let short = ImageStats::new(50);
        assert!((0..50).all(|t| short.wants(t)));
        let long = ImageStats::new(1000);
        assert_eq!(long.want.len(), 177);
        assert!(long.wants(0) && long.wants(999) && !long.wants(3));
        // Two 2 x 1 frames: channel 0 is 0 and 255, so its mean is 0.5 and its count 2 frames.
        let mut s = ImageStats::new(2);
        s.offer(0, 2, 1, &[0, 10, 20, 0, 10, 20]);
        s.offer(1, 2, 1, &[255, 10, 20, 255, 10, 20]);
        s.offer(7, 2, 1, &[9; 6]);
        let st = s.finish();
        assert_eq!(st.count, 2);
        assert!((st.mean[0] - 0.5).abs() < 1e-12 && (st.max[0] - 1.0).abs() < 1e-12 && st.min[1] == st.max[1]);
    }

    #[test]
    fn an_episode_has_its_values_statistics() {
        // 0, 1, ..., 100 and a constant: a quantile is where the counts reach q * 101, within
        // one bin width (100 / 5000).
        let values: Vec<f64> = (0..=100).flat_map(|i| [i as f64, 1.0]).collect();
        let s = Stats::of(&values, 2);
        assert_eq!((s.min.clone(), s.max.clone(), s.mean.clone()), (vec![0.0, 1.0], vec![100.0, 1.0], vec![50.0, 1.0]));
        assert!((s.std[0] - (850.0f64).sqrt()).abs() < 1e-9, "{}", s.std[0]);
        assert_eq!(s.std[1], 0.0);
        for (k, want) in [(1, 10.0), (2, 50.0), (4, 99.0)] {
            assert!((s.q[k][0] - want).abs() < 100.0 / 5000.0 + 1e-9, "{} {}", QUANTILES[k].0, s.q[k][0]);
        }
        // A constant column: every quantile at the one value (within the 1e-10 padding).
        assert!(s.q.iter().all(|q| (q[1] - 1.0).abs() < 1e-9));
        assert_eq!(s.count, 101);
        // One frame: the quantiles are the mean.
        let one = Stats::of(&[3.0], 1);
        assert_eq!((one.q[0][0], one.std[0]), (3.0, 0.0));
    }

    #[test]
    fn quantiles_from_sorted_bins_are_the_histograms() {
        let mut rng = crate::base::rng::Rng::derive(3, 0);
        for n in [2usize, 3, 7, 100, 401] {
            let v: Vec<f64> = (0..n).map(|i| if i % 5 == 0 { 0.25 } else { rng.uniform(-2.0, 3.0) }).collect();
            let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
            let mut h = Histogram::default();
            h.reset(lo, hi, 1e-10);
            v.iter().for_each(|&x| h.add(x));
            let mut bins: Vec<usize> = v.iter().map(|&x| h.bin(x)).collect();
            bins.sort_unstable();
            assert_eq!(h.quantiles_of_bins(&bins), h.quantiles(n as u64), "{n} values");
        }
    }

    #[test]
    fn the_aggregate_pools_means_and_variances_and_weights_quantiles() {
        let a: Vec<f64> = (0..50).map(|i| i as f64).collect();
        let b: Vec<f64> = (50..200).map(|i| i as f64 * 0.5).collect();
        let (sa, sb) = (Stats::of(&a, 1), Stats::of(&b, 1));
        let mut agg = Aggregate::default();
        agg.add(&sa);
        agg.add(&sb);
        let all = Stats::of(&[a.clone(), b.clone()].concat(), 1);
        let got = agg.finish().unwrap();
        assert_eq!((got.min.clone(), got.max.clone(), got.count), (all.min.clone(), all.max.clone(), 200));
        assert!((got.mean[0] - all.mean[0]).abs() < 1e-12);
        assert!((got.std[0] - all.std[0]).abs() < 1e-9, "{} {}", got.std[0], all.std[0]);
        assert!((got.q[2][0] - (50.0 * sa.q[2][0] + 150.0 * sb.q[2][0]) / 200.0).abs() < 1e-12);
        assert!(Aggregate::default().finish().is_none());
        // The running histogram over both, b's wider range re-spanning a's bins: mean and std
        // as over all, quantiles within two bin widths of the histogram over all at once.
        let mut r = Running::default();
        r.update(&a, 1);
        r.update(&b, 1);
        let run = r.finish().unwrap();
        assert!((run.mean[0] - all.mean[0]).abs() < 1e-9 && (run.std[0] - all.std[0]).abs() < 1e-9);
        for k in 0..5 {
            assert!((run.q[k][0] - all.q[k][0]).abs() < 2.0 * 99.5 / 5000.0, "{} {}", run.q[k][0], all.q[k][0]);
        }
        let j = got.to_json(true);
        assert_eq!(j["count"], json!([200]));
        assert_eq!(j["min"], json!([[[0.0]]]));
    }
}
