//! Rendered frames as video: H.264 (OpenH264, Constrained Baseline) in MP4, the codec and
//! container LeRobot's decoders (torchcodec, PyAV) read.
//!
//! An [`Encoder`] turns 8-bit RGB frames into samples: length-prefixed NAL units (the MP4 form,
//! parameter sets left out), the first of each stream and every `gop`-th after it an IDR frame.
//! Colour becomes 4:2:0 BT.601 limited-range YUV by integer arithmetic and is signalled so in the
//! stream, which is what decoders assume for SD video. An [`Mp4File`] holds one video track of
//! such samples at a fixed frame rate: sample `k` starts at exactly `k / fps` s (timescale
//! `1000 * fps`), as LeRobot's timestamp lookup wants. [`summary`] reads an MP4 file's track back
//! for checks.
//!
//! Invariants: encoding is single-threaded at a constant quantiser, so the same frames give the
//! same bytes (OpenH264 is built without its assembly, `.cargo/config.toml`); every stream of
//! one size and quantiser has the same parameter sets, so streams of many episodes concatenate
//! into one track.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VideoError {
    #[error("H.264 encoder: {0}")]
    Encoder(String),
    #[error("video frames must have an even width and height, found {width} x {height}")]
    Odd { width: u32, height: u32 },
    #[error("frame of {found} bytes where {width} x {height} RGB needs {expected}")]
    Frame { width: u32, height: u32, found: usize, expected: usize },
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
}

/// How frames are encoded.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// H.264 quantiser, 0 (best) to 51.
    pub qp: u8,
    /// Frames from one IDR frame to the next.
    pub gop: u32,
}

/// One encoded frame.
pub struct Sample {
    /// NAL units, each after its 4-byte big-endian length; no parameter sets.
    pub bytes: Vec<u8>,
    /// An IDR frame: decoding can start here.
    pub key: bool,
}

/// The stream's sequence and picture parameter sets (NAL units without start codes).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ParameterSets {
    pub sps: Vec<u8>,
    pub pps: Vec<u8>,
}

/// An H.264 stream being encoded.
pub struct Encoder {
    inner: openh264::encoder::Encoder,
    s: Settings,
    yuv: Vec<u8>,
    sets: Option<ParameterSets>,
}

impl Encoder {
    pub fn new(s: Settings) -> Result<Encoder, VideoError> {
        use openh264::encoder::{
            BitRate, Complexity, EncoderConfig, FrameRate, IntraFramePeriod, QpRange, RateControlMode, UsageType,
            VuiConfig,
        };
        if !s.width.is_multiple_of(2) || !s.height.is_multiple_of(2) || s.width == 0 || s.height == 0 {
            return Err(VideoError::Odd { width: s.width, height: s.height });
        }
        let qp = s.qp.min(51);
        let config = EncoderConfig::new()
            .usage_type(UsageType::CameraVideoRealTime)
            // Quality mode held to one quantiser: RC off ignores the range and encodes at 26.
            .rate_control_mode(RateControlMode::Quality)
            .bitrate(BitRate::from_bps(100_000_000))
            .qp(QpRange::new(qp, qp))
            .skip_frames(true)
            .max_frame_rate(FrameRate::from_hz(s.fps as f32))
            .intra_frame_period(IntraFramePeriod::from_num_frames(s.gop.max(1)))
            .scene_change_detect(false)
            .background_detection(false)
            .adaptive_quantization(false)
            .complexity(Complexity::High)
            .num_threads(1)
            .vui(VuiConfig::bt601());
        let inner = openh264::encoder::Encoder::with_api_config(openh264::OpenH264API::from_source(), config)
            .map_err(|e| VideoError::Encoder(e.to_string()))?;
        let n = (s.width * s.height) as usize;
        Ok(Encoder { inner, s, yuv: vec![0; n + n / 2], sets: None })
    }

    /// Encodes one RGB frame (rows top to bottom, 3 bytes a pixel).
    pub fn encode(&mut self, rgb: &[u8]) -> Result<Sample, VideoError> {
        let (w, h) = (self.s.width, self.s.height);
        let expected = (w * h * 3) as usize;
        if rgb.len() != expected {
            return Err(VideoError::Frame { width: w, height: h, found: rgb.len(), expected });
        }
        rgb_to_i420(rgb, w as usize, h as usize, &mut self.yuv);
        let (wu, hu) = (w as usize, h as usize);
        let (y, uv) = self.yuv.split_at(wu * hu);
        let (u, v) = uv.split_at(wu * hu / 4);
        let yuv = openh264::formats::YUVSlices::new((y, u, v), (wu, hu), (wu, wu / 2, wu / 2));
        let out = self.inner.encode(&yuv).map_err(|e| VideoError::Encoder(e.to_string()))?;
        let mut sample = Sample { bytes: Vec::new(), key: false };
        let (mut sps, mut pps) = (None, None);
        for l in 0..out.num_layers() {
            let Some(layer) = out.layer(l) else { continue };
            for i in 0..layer.nal_count() {
                let Some(nal) = layer.nal_unit(i) else { continue };
                let nal = strip_start_code(nal);
                match nal.first().map(|b| b & 0x1f) {
                    Some(7) => sps = Some(nal.to_vec()),
                    Some(8) => pps = Some(nal.to_vec()),
                    Some(t) => {
                        sample.key |= t == 5;
                        sample.bytes.extend_from_slice(&(nal.len() as u32).to_be_bytes());
                        sample.bytes.extend_from_slice(nal);
                    }
                    None => {}
                }
            }
        }
        if let (Some(sps), Some(pps)) = (sps, pps) {
            let sets = ParameterSets { sps, pps };
            match &self.sets {
                Some(old) if *old != sets => {
                    return Err(VideoError::Encoder("the parameter sets changed within a stream".into()));
                }
                _ => self.sets = Some(sets),
            }
        }
        if sample.bytes.is_empty() {
            return Err(VideoError::Encoder("a frame gave no picture (frame skipping is off)".into()));
        }
        Ok(sample)
    }

    /// The parameter sets, once a frame is encoded.
    pub fn parameter_sets(&self) -> Option<&ParameterSets> {
        self.sets.as_ref()
    }
}

fn strip_start_code(nal: &[u8]) -> &[u8] {
    if nal.starts_with(&[0, 0, 0, 1]) {
        &nal[4..]
    } else if nal.starts_with(&[0, 0, 1]) {
        &nal[3..]
    } else {
        nal
    }
}

/// BT.601 limited range, 4:2:0 (chroma from each 2 x 2 block's mean), planar Y, U, V.
fn rgb_to_i420(rgb: &[u8], w: usize, h: usize, out: &mut [u8]) {
    let (y_plane, uv) = out.split_at_mut(w * h);
    let (u_plane, v_plane) = uv.split_at_mut(w * h / 4);
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        let (r, g, b) = (px[0] as i32, px[1] as i32, px[2] as i32);
        y_plane[i] = (((66 * r + 129 * g + 25 * b + 128) >> 8) + 16) as u8;
    }
    for cy in 0..h / 2 {
        for cx in 0..w / 2 {
            let (mut r, mut g, mut b) = (0i32, 0i32, 0i32);
            for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                let p = ((2 * cy + dy) * w + 2 * cx + dx) * 3;
                r += rgb[p] as i32;
                g += rgb[p + 1] as i32;
                b += rgb[p + 2] as i32;
            }
            let (r, g, b) = ((r + 2) >> 2, (g + 2) >> 2, (b + 2) >> 2);
            let k = cy * (w / 2) + cx;
            u_plane[k] = (((-38 * r - 74 * g + 112 * b + 128) >> 8) + 128).clamp(0, 255) as u8;
            v_plane[k] = (((112 * r - 94 * g - 18 * b + 128) >> 8) + 128).clamp(0, 255) as u8;
        }
    }
}

/// Media time units per frame; the timescale is `TICKS * fps`.
const TICKS: u32 = 1000;

/// The timescale of a video at `fps` frames per second, when a whole number.
pub(crate) fn timescale(fps: f64) -> Option<u32> {
    let t = fps * TICKS as f64;
    (t.is_finite() && t >= 1.0 && t <= u32::MAX as f64 && t.fract() == 0.0).then_some(t as u32)
}

/// An MP4 file with one H.264 track being written.
pub(crate) struct Mp4File {
    path: PathBuf,
    w: mp4::Mp4Writer<BufWriter<File>>,
    frames: u64,
    bytes: u64,
}

impl Mp4File {
    pub(crate) fn create(path: &Path, s: &Settings, sets: &ParameterSets) -> Result<Mp4File, VideoError> {
        let err = |e: &dyn std::fmt::Display| VideoError::File { path: path.into(), message: e.to_string() };
        let ts = timescale(s.fps).ok_or_else(|| err(&format!("fps {} is not a multiple of 1/{TICKS}", s.fps)))?;
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| err(&e))?;
        }
        let f = BufWriter::new(File::create(path).map_err(|e| err(&e))?);
        let brand = |b: &str| b.parse::<mp4::FourCC>().map_err(|e| err(&e));
        let config = mp4::Mp4Config {
            major_brand: brand("isom")?,
            minor_version: 512,
            compatible_brands: vec![brand("isom")?, brand("iso2")?, brand("avc1")?, brand("mp41")?],
            timescale: ts,
        };
        let mut w = mp4::Mp4Writer::write_start(f, &config).map_err(|e| err(&e))?;
        let avc = mp4::AvcConfig {
            width: s.width as u16,
            height: s.height as u16,
            seq_param_set: sets.sps.clone(),
            pic_param_set: sets.pps.clone(),
        };
        let track = mp4::TrackConfig {
            track_type: mp4::TrackType::Video,
            timescale: ts,
            language: "und".into(),
            media_conf: mp4::MediaConfig::AvcConfig(avc),
        };
        w.add_track(&track).map_err(|e| err(&e))?;
        Ok(Mp4File { path: path.into(), w, frames: 0, bytes: 0 })
    }

    /// Frames written so far.
    pub(crate) fn frames(&self) -> u64 {
        self.frames
    }

    /// Sample bytes written so far.
    pub(crate) fn bytes(&self) -> u64 {
        self.bytes
    }

    pub(crate) fn push(&mut self, bytes: &[u8], key: bool) -> Result<(), VideoError> {
        let sample = mp4::Mp4Sample {
            start_time: self.frames * TICKS as u64,
            duration: TICKS,
            rendering_offset: 0,
            is_sync: key,
            bytes: mp4::Bytes::copy_from_slice(bytes),
        };
        self.w
            .write_sample(1, &sample)
            .map_err(|e| VideoError::File { path: self.path.clone(), message: e.to_string() })?;
        self.frames += 1;
        self.bytes += bytes.len() as u64;
        Ok(())
    }

    /// Writes the index and closes the file; returns its frames and size, bytes.
    pub(crate) fn finish(mut self) -> Result<(u64, u64), VideoError> {
        let err = |e: &dyn std::fmt::Display| VideoError::File { path: self.path.clone(), message: e.to_string() };
        self.w.write_end().map_err(|e| err(&e))?;
        let mut f = self.w.into_writer();
        std::io::Write::flush(&mut f).map_err(|e| err(&e))?;
        let size = f.get_ref().metadata().map_err(|e| err(&e))?.len();
        Ok((self.frames, size))
    }
}

/// An MP4 file's first video track, read back.
#[derive(Debug, PartialEq)]
pub(crate) struct Summary {
    pub(crate) codec: String,
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) frames: u64,
    /// Frames per second from the track's timing; `None` when samples differ in duration.
    pub(crate) fps: Option<f64>,
    /// Indices of the sync (key) frames.
    pub(crate) keys: Vec<u64>,
}

pub(crate) fn summary(path: &Path) -> Result<Summary, VideoError> {
    let err = |e: &dyn std::fmt::Display| VideoError::File { path: path.into(), message: e.to_string() };
    let f = File::open(path).map_err(|e| err(&e))?;
    let size = f.metadata().map_err(|e| err(&e))?.len();
    let r = mp4::Mp4Reader::read_header(std::io::BufReader::new(f), size).map_err(|e| err(&e))?;
    let (_, t) = r
        .tracks()
        .iter()
        .find(|(_, t)| matches!(t.track_type(), Ok(mp4::TrackType::Video)))
        .ok_or_else(|| err(&"no video track"))?;
    let stbl = &t.trak.mdia.minf.stbl;
    let frames = t.sample_count() as u64;
    let fps = match stbl.stts.entries.as_slice() {
        [e] if e.sample_delta > 0 => Some(t.timescale() as f64 / e.sample_delta as f64),
        _ => None,
    };
    let keys = match &stbl.stss {
        Some(s) => s.entries.iter().map(|&k| k as u64 - 1).collect(),
        None => (0..frames).collect(),
    };
    Ok(Summary {
        codec: t.media_type().map(|m| m.to_string()).unwrap_or_default(),
        width: t.width() as u32,
        height: t.height() as u32,
        frames,
        fps,
        keys,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A moving gradient with a square, `k`th frame.
    fn frame(w: usize, h: usize, k: usize) -> Vec<u8> {
        let mut v = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let p = (y * w + x) * 3;
                v[p] = ((x + k) % 256) as u8;
                v[p + 1] = (y % 256) as u8;
                v[p + 2] = if (x + 2 * k) % w < 40 && y > h / 3 && y < 2 * h / 3 { 230 } else { 40 };
            }
        }
        v
    }

    fn settings(qp: u8) -> Settings {
        Settings { width: 64, height: 48, fps: 20.0, qp, gop: 10 }
    }

    #[test]
    fn the_same_frames_give_the_same_bytes_and_a_key_frame_every_gop() {
        let run = |qp| {
            let mut e = Encoder::new(settings(qp)).unwrap();
            let s: Vec<Sample> = (0..25).map(|k| e.encode(&frame(64, 48, k)).unwrap()).collect();
            (s, e.parameter_sets().cloned().unwrap())
        };
        let (a, sets) = run(24);
        let (b, _) = run(24);
        assert!(a.iter().zip(&b).all(|(x, y)| x.bytes == y.bytes && x.key == y.key));
        let keys: Vec<usize> = a.iter().enumerate().filter(|(_, s)| s.key).map(|(k, _)| k).collect();
        assert_eq!(keys, [0, 10, 20]);
        assert_eq!(sets.sps[0] & 0x1f, 7);
        // A finer quantiser costs more bytes.
        let (fine, _) = run(12);
        let size = |s: &[Sample]| s.iter().map(|s| s.bytes.len()).sum::<usize>();
        assert!(size(&fine) > size(&a), "qp 12: {} bytes, qp 24: {}", size(&fine), size(&a));
    }

    #[test]
    fn an_mp4_file_reads_back_with_its_frames_rate_and_key_frames() {
        let dir = std::env::temp_dir().join(format!("automoma-video-{}", std::process::id()));
        let path = dir.join("v.mp4");
        let mut e = Encoder::new(settings(24)).unwrap();
        let samples: Vec<Sample> = (0..23).map(|k| e.encode(&frame(64, 48, k)).unwrap()).collect();
        let mut f = Mp4File::create(&path, &settings(24), e.parameter_sets().unwrap()).unwrap();
        for s in &samples {
            f.push(&s.bytes, s.key).unwrap();
        }
        let (frames, size) = f.finish().unwrap();
        assert_eq!(frames, 23);
        assert_eq!(size, std::fs::metadata(&path).unwrap().len());
        let s = summary(&path).unwrap();
        assert_eq!((s.width, s.height, s.frames, s.fps), (64, 48, 23, Some(20.0)));
        assert_eq!(s.keys, [0, 10, 20]);
        assert!(s.codec.contains("avc") || s.codec.contains("h264"), "{}", s.codec);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn odd_sizes_and_short_frames_are_errors() {
        assert!(matches!(
            Encoder::new(Settings { width: 63, ..settings(24) }),
            Err(VideoError::Odd { width: 63, height: 48 })
        ));
        let mut e = Encoder::new(settings(24)).unwrap();
        assert!(matches!(e.encode(&[0; 10]), Err(VideoError::Frame { found: 10, .. })));
        assert_eq!(timescale(20.0), Some(20_000));
        assert_eq!(timescale(29.97), Some(29_970));
        assert_eq!(timescale(1.0 / 3.0), None);
    }
}
