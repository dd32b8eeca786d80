//! LeRobot's statistics of a group's features as its episodes arrive (`crate::outputs::stats`
//! has the arithmetic): each episode's, for the `stats/<feature>/<stat>` columns of
//! `meta/episodes`, and the group's, for `meta/stats.json`.

use crate::outputs::stats::{self, Aggregate, Running, Stats};
use arrow_array::ArrayRef;
use arrow_array::builder::ListBuilder;
use serde_json::Value;
use std::sync::Arc;

/// A group's statistics as its episodes arrive: each episode's (`meta/episodes` `stats/*`) and
/// the group's (`meta/stats.json`): numeric features over every frame (LeRobot's running
/// histograms), colour images aggregated from the episodes' samples as LeRobot does.
#[derive(Default)]
pub(super) struct GroupStats {
    running: Vec<(String, Running)>,
    images: Vec<(String, Aggregate)>,
}

impl GroupStats {
    /// An episode's features: `numeric` (name, values row-major, width) over every frame, and
    /// each camera's colour images over LeRobot's sample of them (`rgb(camera)`: the episode's
    /// PNGs); returns the episode's statistics, in that order.
    pub(super) fn add<'a>(
        &mut self,
        numeric: Vec<(&'static str, Vec<f64>, usize)>,
        cams: &[(String, (u32, u32))],
        rgb: impl Fn(usize) -> &'a [Vec<u8>],
    ) -> Vec<(String, Stats)> {
        let mut out = Vec::with_capacity(numeric.len() + cams.len());
        for (i, (name, values, d)) in numeric.into_iter().enumerate() {
            if self.running.len() <= i {
                self.running.push((name.to_string(), Running::default()));
            }
            self.running[i].1.update(&values, d);
            out.push((name.to_string(), Stats::of(&values, d)));
        }
        for (ci, (cam, _)) in cams.iter().enumerate() {
            let name = format!("observation.images.{cam}");
            let s = image_stats(rgb(ci));
            if self.images.len() <= ci {
                self.images.push((name.clone(), Aggregate::default()));
            }
            self.images[ci].1.add(&s);
            out.push((name, s));
        }
        out
    }

    /// `meta/stats.json`'s content: every feature's statistics over the group.
    pub(super) fn to_json(&self) -> Value {
        let mut out = serde_json::Map::new();
        for (name, r) in &self.running {
            if let Some(s) = r.finish() {
                out.insert(name.clone(), s.to_json(false));
            }
        }
        for (name, a) in &self.images {
            if let Some(s) = a.finish() {
                out.insert(name.clone(), s.to_json(true));
            }
        }
        Value::Object(out)
    }
}

pub(super) fn is_image(feature: &str) -> bool {
    feature.starts_with("observation.images.")
}

/// LeRobot's statistics of an episode's colour images: about 100 frames evenly spaced (all of a
/// shorter episode; `len^0.75` of a longer one), each taken every `w / 150`th pixel when 300
/// pixels or more across, per channel over every pixel, then divided by 255.
fn image_stats(pngs: &[Vec<u8>]) -> Stats {
    let len = pngs.len();
    let want = if len < 100 { len } else { ((len as f64).powf(0.75) as usize).clamp(100, 10_000) };
    let mut channels: [Vec<u8>; 3] = Default::default();
    let mut count = 0;
    for i in 0..want {
        let at = if want < 2 { 0.0 } else { i as f64 * (len - 1) as f64 / (want - 1) as f64 };
        let Some((w, h, px)) = decode_rgb(&pngs[at.round_ties_even() as usize]) else { continue };
        let step = if w.max(h) < 300 {
            1
        } else if w > h {
            w / 150
        } else {
            h / 150
        }
        .max(1);
        for y in (0..h).step_by(step) {
            for x in (0..w).step_by(step) {
                for (ch, out) in channels.iter_mut().enumerate() {
                    out.push(px[(y * w + x) * 3 + ch]);
                }
            }
        }
        count += 1;
    }
    Stats::of_columns(channels.iter().map(|c| c.iter().map(|&v| v as f64)), count).scaled(1.0 / 255.0)
}

/// An RGB PNG's width, height and pixels.
fn decode_rgb(png_bytes: &[u8]) -> Option<(usize, usize, Vec<u8>)> {
    let mut d = png::Decoder::new(std::io::Cursor::new(png_bytes)).read_info().ok()?;
    let mut buf = vec![0; d.output_buffer_size()?];
    let info = d.next_frame(&mut buf).ok()?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return None;
    }
    buf.truncate(info.buffer_size());
    Some((info.width as usize, info.height as usize, buf))
}

/// The `stats/<feature>/<stat>` columns of `meta/episodes`, one row per episode, as LeRobot
/// writes them: `list<double>` per dimension (`count`: `list<int64>`), images' values as
/// `(channels, 1, 1)` nested lists.
pub(super) fn stats_columns(ep_stats: &[Vec<(String, Stats)>]) -> Vec<(String, ArrayRef)> {
    use arrow_array::builder::{Float64Builder, Int64Builder};
    let Some(first) = ep_stats.first() else { return Vec::new() };
    let mut cols = Vec::new();
    for (fi, (feature, _)) in first.iter().enumerate() {
        for name in stats::NAMES {
            let col: ArrayRef = if name == "count" {
                let mut b = ListBuilder::new(Int64Builder::new());
                for ep in ep_stats {
                    b.values().append_value(ep[fi].1.count as i64);
                    b.append(true);
                }
                Arc::new(b.finish())
            } else if is_image(feature) {
                let mut b = ListBuilder::new(ListBuilder::new(ListBuilder::new(Float64Builder::new())));
                for ep in ep_stats {
                    for v in ep[fi].1.get(name) {
                        b.values().values().values().append_value(*v);
                        b.values().values().append(true);
                        b.values().append(true);
                    }
                    b.append(true);
                }
                Arc::new(b.finish())
            } else {
                let mut b = ListBuilder::new(Float64Builder::new());
                for ep in ep_stats {
                    b.values().append_slice(ep[fi].1.get(name));
                    b.append(true);
                }
                Arc::new(b.finish())
            };
            cols.push((format!("stats/{feature}/{name}"), col));
        }
    }
    cols
}
