//! LeRobot's statistics of a group's features as its episodes arrive (`crate::outputs::stats`
//! has the arithmetic): each episode's, for the `stats/<feature>/<stat>` columns of
//! `meta/episodes`, and the group's, for `meta/stats.json`.

use crate::outputs::stats::{self, Aggregate, ImageStats, Running, Stats};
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
    /// `images`, each camera's colour statistics over LeRobot's sample of its frames
    /// ([`image_stats`], or the render's for video); returns the episode's statistics, in that
    /// order.
    pub(super) fn add(
        &mut self,
        numeric: Vec<(&'static str, Vec<f64>, usize)>,
        images: Vec<(String, Stats)>,
    ) -> Vec<(String, Stats)> {
        let mut out = Vec::with_capacity(numeric.len() + images.len());
        for (i, (name, values, d)) in numeric.into_iter().enumerate() {
            if self.running.len() <= i {
                self.running.push((name.to_string(), Running::default()));
            }
            self.running[i].1.update(&values, d);
            out.push((name.to_string(), Stats::of(&values, d)));
        }
        for (ci, (name, s)) in images.into_iter().enumerate() {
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

/// LeRobot's statistics of an episode's colour images ([`ImageStats`]), from its PNGs.
pub(super) fn image_stats(pngs: &[Vec<u8>]) -> Stats {
    let mut acc = ImageStats::new(pngs.len());
    for (t, png) in pngs.iter().enumerate() {
        if acc.wants(t)
            && let Some((w, h, px)) = decode_rgb(png)
        {
            acc.offer(t, w, h, &px);
        }
    }
    acc.finish()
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
