//! B-mode-like ultrasound frames of a phantom, rendered from the same scene as q*.
//!
//! This module owns image formation. A frame is formed the way a scanner forms one:
//!
//! 1. **Beam space.** `beams x samples` echo amplitudes along the probe's beams (a fan from a
//!    virtual apex for a convex probe, parallel lines for a linear one). Each sample's echo comes
//!    from the material there: gel (weak scatter) with a specular line at each gel interface,
//!    tissue, the bladder's anechoic fluid with a bright posterior wall, distractors.
//! 2. **Propagation.** Along each beam the two-way attenuation accumulates sample by sample
//!    (fluid barely attenuates, so tissue behind the bladder is brighter: posterior acoustic
//!    enhancement; a shadowing distractor attenuates almost everything behind it: acoustic
//!    shadow), and every interface passed multiplies by its two-way coupling `c_i^2`. Poorly
//!    coupled interfaces also ring (reverberation lines) and beams outside the contact footprint
//!    are shadowed (dark edges of the fan at low force).
//! 3. **Speckle and noise.** The echo amplitude multiplies a complex Gaussian field smoothed over
//!    a few samples and beams (correlated, Rayleigh-distributed speckle); electronic noise is
//!    added at the configured SNR budget before the time-gain compensation, which undoes the
//!    nominal tissue attenuation (so noise rises with depth).
//! 4. **Display.** Log compression over the dynamic range with the phantom's gain plus a random
//!    per-frame gain, then scan conversion to `width x height` pixels (bilinear, square pixels).
//!
//! The look follows q*: the same coupling, deformation, visibility and cross-section that lower
//! q* darken, blur, shrink, hide or shadow the bladder in the frame. Everything random comes from
//! the seed (ChaCha8), so a frame is a pure function of its inputs.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::SaveError;
use crate::phantom::{Phantom, Probe};
use crate::scene::{Beams, Scene, Section};

/// A probe position in region coordinates (the probe presses along -z, its imaging plane is the
/// x-z plane through this point).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
}

impl Pose {
    /// A pose at (x, y) m.
    pub fn new(x_m: f64, y_m: f64) -> Self {
        Self { x_m, y_m }
    }
}

/// How frames are formed and displayed.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderConfig {
    /// Output width, pixels (default 256).
    pub width: usize,
    /// Output height, pixels (default 256).
    pub height: usize,
    /// Beams across the aperture (default 160).
    pub beams: usize,
    /// Samples along each beam (default 256).
    pub samples: usize,
    /// Displayed dynamic range, dB (default 50).
    pub dynamic_range_db: f64,
    /// Level (dB above unit tissue echo) shown as full white (default 24).
    pub white_level_db: f64,
    /// Per-frame random gain, uniform in +-this, dB (default 2).
    pub gain_jitter_db: f64,
    /// Speckle correlation half-length along the beam, samples (default 1).
    pub speckle_axial: usize,
    /// Speckle correlation half-width across beams (default 1).
    pub speckle_lateral: usize,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            width: 256,
            height: 256,
            beams: 160,
            samples: 256,
            dynamic_range_db: 50.0,
            white_level_db: 24.0,
            gain_jitter_db: 2.0,
            speckle_axial: 1,
            speckle_lateral: 1,
        }
    }
}

/// An 8-bit grey B-mode frame, row-major from the top-left (the probe face is at the top,
/// region +x to the right).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Pixels, `pixels[row * width + col]`.
    pub pixels: Vec<u8>,
    /// Size of a (square) pixel, m.
    pub pixel_spacing_m: f64,
    /// Receive gain the frame was displayed with (phantom gain plus jitter), dB.
    pub gain_db: f64,
}

impl Frame {
    /// The pixel at (col, row).
    pub fn get(&self, col: usize, row: usize) -> u8 {
        self.pixels[row * self.width + col]
    }

    /// Mean grey value.
    pub fn mean(&self) -> f64 {
        self.pixels.iter().map(|&p| f64::from(p)).sum::<f64>() / self.pixels.len().max(1) as f64
    }

    /// Writes the frame as an 8-bit grey PNG.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), SaveError> {
        save_gray_png(path, &self.pixels, self.width, self.height)
    }
}

/// Writes 8-bit grey pixels (row-major) as a PNG.
pub fn save_gray_png(
    path: impl AsRef<Path>,
    pixels: &[u8],
    width: usize,
    height: usize,
) -> Result<(), SaveError> {
    let path = path.as_ref();
    image::save_buffer(
        path,
        pixels,
        width as u32,
        height as u32,
        image::ExtendedColorType::L8,
    )
    .map_err(|source| SaveError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// One frame with a fresh [`Renderer`]; for many frames keep a renderer (it caches the scan
/// conversion table).
pub fn render(
    phantom: &Phantom,
    pose: Pose,
    force_n: f64,
    config: &RenderConfig,
    seed: u64,
) -> Frame {
    Renderer::new(config.clone()).render(phantom, pose, force_n, seed)
}

/// Scan-conversion entry of one output pixel.
#[derive(Debug, Clone, Copy)]
struct Tap {
    /// Index of the top-left beam-space sample, or `u32::MAX` outside the image.
    base: u32,
    /// Weight of the next beam.
    wu: f32,
    /// Weight of the next sample.
    ws: f32,
    /// Beam coordinate u of the pixel (for masks).
    u: f32,
}

/// Renders frames; caches the scan-conversion table for its probe and size, and its buffers.
#[derive(Debug, Clone)]
pub struct Renderer {
    config: RenderConfig,
    probe: Option<Probe>,
    taps: Vec<Tap>,
    spacing: f64,
    z_top: f64,
    // Beam-space buffers: speckle I, Q, scratch, and the displayed level (0..=255).
    re: Vec<f32>,
    im: Vec<f32>,
    tmp: Vec<f32>,
    level: Vec<f32>,
}

/// Tissue echo amplitude (unit) and material echo levels, relative amplitudes.
const GEL_ECHO: f64 = 0.18;
const BLADDER_FLUID_ECHO: f64 = 0.02;
const CYST_FLUID_ECHO: f64 = 0.05;
const CALCIFIED_ECHO: f64 = 2.5;
/// Fluid attenuation relative to tissue.
const FLUID_ATTENUATION: f64 = 0.1;
/// One-way attenuation inside a calcified (shadowing) distractor, dB/cm.
const CALCIFIED_ATTENUATION_DB_PER_CM: f64 = 30.0;

impl Renderer {
    /// A renderer for frames of this configuration (width, height, beams, samples at least 2).
    pub fn new(mut config: RenderConfig) -> Self {
        config.width = config.width.max(2);
        config.height = config.height.max(2);
        config.beams = config.beams.max(2);
        config.samples = config.samples.max(2);
        let n = config.beams * config.samples;
        Self {
            config,
            probe: None,
            taps: Vec::new(),
            spacing: 0.0,
            z_top: 0.0,
            re: vec![0.0; n],
            im: vec![0.0; n],
            tmp: vec![0.0; n],
            level: vec![0.0; n],
        }
    }

    /// The configuration.
    pub fn config(&self) -> &RenderConfig {
        &self.config
    }

    fn prepare(&mut self, probe: &Probe) {
        if self.probe.as_ref() == Some(probe) {
            return;
        }
        let beams = Beams::new(probe);
        let (span, z_top, z_bottom) = beams.bounds();
        let (w, h) = (self.config.width, self.config.height);
        let spacing = (span / w as f64).max((z_bottom - z_top) / h as f64);
        let (nb, ns) = (self.config.beams, self.config.samples);
        let ds = probe.depth_m / ns as f64;
        self.taps.clear();
        self.taps.reserve(w * h);
        for row in 0..h {
            let z = z_top + (row as f64 + 0.5) * spacing;
            for col in 0..w {
                let xi = (col as f64 + 0.5 - 0.5 * w as f64) * spacing;
                let (u, s) = beams.beam_of(xi, z);
                let outside = !(-1.0..=1.0).contains(&u) || !(0.0..=probe.depth_m).contains(&s);
                if outside {
                    self.taps.push(Tap {
                        base: u32::MAX,
                        wu: 0.0,
                        ws: 0.0,
                        u: u as f32,
                    });
                    continue;
                }
                // Beam j sits at u_j = -1 + (2j + 1) / nb; sample k at s_k = (k + 0.5) ds.
                let fj = ((u + 1.0) * 0.5 * nb as f64 - 0.5).clamp(0.0, (nb - 1) as f64 - 1e-6);
                let fk = (s / ds - 0.5).clamp(0.0, (ns - 1) as f64 - 1e-6);
                let (j, k) = (fj as usize, fk as usize);
                let (j, k) = (j.min(nb - 2), k.min(ns - 2));
                self.taps.push(Tap {
                    base: (j * ns + k) as u32,
                    wu: (fj - j as f64) as f32,
                    ws: (fk - k as f64) as f32,
                    u: u as f32,
                });
            }
        }
        self.spacing = spacing;
        self.z_top = z_top;
        self.probe = Some(probe.clone());
    }

    /// Renders the frame of a probe at `pose` pressing with `force_n`, with speckle, noise and
    /// gain jitter drawn from `seed`.
    pub fn render(&mut self, phantom: &Phantom, pose: Pose, force_n: f64, seed: u64) -> Frame {
        self.prepare(&phantom.probe);
        let scene = Scene::new(phantom, pose.x_m, pose.y_m, force_n);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let jitter = if self.config.gain_jitter_db > 0.0 {
            rng.random_range(-self.config.gain_jitter_db..=self.config.gain_jitter_db)
        } else {
            0.0
        };
        let gain_db = phantom.acoustics.gain_db + jitter;
        self.speckle(&mut rng);
        self.beam_space(phantom, &scene, pose, gain_db, &mut rng);
        let (w, h) = (self.config.width, self.config.height);
        let ns = self.config.samples;
        let mut pixels = vec![0u8; w * h];
        for (px, tap) in pixels.iter_mut().zip(&self.taps) {
            if tap.base == u32::MAX {
                continue;
            }
            let b = tap.base as usize;
            let l = &self.level;
            let top = l[b] + (l[b + ns] - l[b]) * tap.wu;
            let bottom = l[b + 1] + (l[b + ns + 1] - l[b + 1]) * tap.wu;
            *px = (top + (bottom - top) * tap.ws) as u8;
        }
        Frame {
            width: w,
            height: h,
            pixels,
            pixel_spacing_m: self.spacing,
            gain_db,
        }
    }

    /// Which pixels of the frame at this pose and force show the bladder's cross-section (inside
    /// the imaged sector and the contact footprint): the ground-truth segmentation.
    pub fn bladder_mask(&mut self, phantom: &Phantom, pose: Pose, force_n: f64) -> Vec<bool> {
        self.prepare(&phantom.probe);
        let scene = Scene::new(phantom, pose.x_m, pose.y_m, force_n);
        let (w, h) = (self.config.width, self.config.height);
        let Some(b) = scene.bladder else {
            return vec![false; w * h];
        };
        let mut mask = Vec::with_capacity(w * h);
        for row in 0..h {
            let z = self.z_top + (row as f64 + 0.5) * self.spacing;
            for col in 0..w {
                let tap = self.taps[row * w + col];
                let xi = (col as f64 + 0.5 - 0.5 * w as f64) * self.spacing;
                let inside = tap.base != u32::MAX
                    && f64::from(tap.u.abs()) <= scene.footprint
                    && norm_radius2(&b, xi, z) < 1.0;
                mask.push(inside);
            }
        }
        mask
    }

    /// Fills `re`, `im` with unit-variance correlated complex Gaussian speckle.
    fn speckle(&mut self, rng: &mut ChaCha8Rng) {
        let (nb, ns) = (self.config.beams, self.config.samples);
        for (r, i) in self.re.iter_mut().zip(self.im.iter_mut()) {
            let bits: u64 = rng.random();
            *r = irwin_hall4(bits as u32);
            *i = irwin_hall4((bits >> 32) as u32);
        }
        let (ka, kl) = (self.config.speckle_axial, self.config.speckle_lateral);
        for buf in [&mut self.re, &mut self.im] {
            box_blur(buf, &mut self.tmp, nb, ns, ka, kl);
        }
    }

    /// Fills `level` (display grey 0..=255 per beam-space sample).
    fn beam_space(
        &mut self,
        phantom: &Phantom,
        scene: &Scene,
        pose: Pose,
        gain_db: f64,
        rng: &mut ChaCha8Rng,
    ) {
        let (nb, ns) = (self.config.beams, self.config.samples);
        let beams = scene.beams;
        let ds = beams.depth / ns as f64;
        let ac = &phantom.acoustics;
        let ln10_20 = std::f64::consts::LN_10 / 20.0;
        // Per-sample one-way amplitude decay factors (natural log units per sample).
        let k_tissue = ac.tissue_attenuation_db_per_cm * 100.0 * ds * ln10_20;
        let k_gel = ac.gel_attenuation_db_per_cm * 100.0 * ds * ln10_20;
        let k_calc = CALCIFIED_ATTENUATION_DB_PER_CM * 100.0 * ds * ln10_20;
        let noise_power = 10f64.powf(-ac.snr_budget_db / 10.0);
        let dr = self.config.dynamic_range_db;
        let black_db = self.config.white_level_db - dr;
        let scale = 255.0 / dr;
        let gel_total = scene.gel_total();
        let layers = scene.layers;
        let line_sigma = 0.00035_f64.max(0.8 * ds);
        let c0 = scene.coupling[0];
        // Face ring-down and reverberation of a poorly coupled face.
        let face_ring = 1.0 + 2.0 * (1.0 - c0);
        let bladder = scene.bladder;
        // Phase aberration through air pockets blurs boundaries; reverberation between poorly
        // coupled interfaces fills the image with clutter (anechoic regions turn grey).
        let aberration = 1.0 - scene.transmission;
        // (Sound must enter to reverberate: no clutter from a face in the air.)
        let clutter_power = (0.5 * aberration * c0.sqrt()).powi(2);
        let blur = bladder.map_or(0.1, |b| {
            0.06 + 0.6 * (1.0 - b.rho).powi(2)
                + 0.25 * scene.deform_excess.min(2.0)
                + 0.4 * aberration
        });
        let wall_gain = bladder.map_or(0.0, |b| 3.0 * b.rho * b.rho);
        let fluid_echo = bladder.map_or(0.0, |b| BLADDER_FLUID_ECHO + 0.5 * (1.0 - b.rho).powi(2));
        let wobble = 0.06 * scene.deform_excess.min(2.0);
        let phase = pose.x_m * 400.0 + pose.y_m * 300.0;
        let region_x = pose.x_m;
        // Per-sample growth of the TGC-amplified noise power and decay of the clutter.
        let noise_step = (4.0 * k_tissue).exp();
        let clutter_step = (-ds / 0.04).exp();
        for j in 0..nb {
            let u = -1.0 + (2 * j + 1) as f64 / nb as f64;
            // Contact footprint: beams outside it are shadowed.
            let edge = smoothstep(scene.footprint + 0.06, scene.footprint - 0.06, u.abs());
            let face = (c0 * c0) * (0.03 + 0.97 * edge);
            let mut log_amp = face.max(1e-12).ln(); // accumulated two-way amplitude, ln
            let mut passed = 0usize; // interfaces below the face already passed
            let row = j * ns;
            let (x0, z0, dx, dz) = beams.ray(u);
            // A faint tissue texture fixed to the phantom: sin(700 x) cos(500 depth), stepped
            // along the ray by rotation (x and depth are linear in the range).
            let mut tex_x = Rotation::new(700.0 * (region_x + x0 + dx * 0.5 * ds), 700.0 * dx * ds);
            let mut tex_z =
                Rotation::new(500.0 * (z0 + dz * 0.5 * ds - gel_total), 500.0 * dz * ds);
            let mut noise_gain = noise_power * (2.0 * k_tissue).exp();
            let mut clutter = clutter_power * (-0.5 * ds / 0.04).exp();
            for k in 0..ns {
                let s = (k as f64 + 0.5) * ds;
                let (xi, z) = (x0 + dx * s, z0 + dz * s);
                let zeta = z.max(0.0);
                let mut echo;
                let mut decay = k_tissue;
                if zeta < gel_total {
                    echo = GEL_ECHO;
                    decay = k_gel;
                } else {
                    echo = 1.0 + 0.15 * tex_x.sin * tex_z.cos;
                }
                tex_x.step();
                tex_z.step();
                // Gel interfaces: a specular line; once passed, their two-way coupling.
                for i in 1..=layers {
                    let zi = i as f64 * scene.gel_t;
                    let d = (zeta - zi) / line_sigma;
                    if d.abs() < 4.0 {
                        let ci = scene.coupling[i];
                        echo += (2.0 + 4.0 * (1.0 - ci)) * (-d * d).exp();
                    }
                    if i > passed && zeta >= zi {
                        passed = i;
                        let ci = scene.coupling[i];
                        log_amp += 2.0 * ci.max(1e-6).ln();
                    }
                    // Reverberations of a badly coupled interface at multiples of its depth.
                    let ci = scene.coupling[i];
                    if ci < 0.9 {
                        for m in 2..=3 {
                            let dm = (zeta - m as f64 * zi) / line_sigma;
                            if dm.abs() < 4.0 {
                                echo += 2.0 * (1.0 - ci).powi(m) * (-dm * dm).exp();
                            }
                        }
                    }
                }
                // Face ring-down: bright lines in the first millimetres, longer when uncoupled.
                // It never entered the phantom, so no coupling loss applies to it.
                let mut ring_amp = 0.0;
                if s < 0.015 {
                    let ring = (s / 0.002).fract();
                    let reach = 0.0015 + 0.006 * (1.0 - c0);
                    ring_amp = face_ring * (-s / reach).exp() * (1.0 - 2.0 * (ring - 0.5).abs());
                }
                if let Some(b) = &bladder {
                    let r2 = norm_radius2(b, xi, z);
                    if r2 < 2.5 {
                        let mut r = r2.sqrt();
                        if wobble > 0.0 && r > 0.6 {
                            let ang = ((z - b.z) / b.h).atan2((xi - b.e) / b.w);
                            r *= 1.0 + wobble * (5.0 * ang + phase).sin();
                        }
                        let inside = smoothstep(1.0 + blur, 1.0 - blur, r);
                        echo = echo * (1.0 - inside) + fluid_echo * inside;
                        decay *= 1.0 - (1.0 - FLUID_ATTENUATION) * inside;
                        // Walls: bright where the beam meets them head on, brightest posterior.
                        let dz = (z - b.z) / b.h;
                        let facing = (dz / r.max(1e-6)).clamp(-1.0, 1.0);
                        let wall = (-((r - 1.0) / (blur + 0.05)).powi(2)).exp();
                        let strength = if facing > 0.0 {
                            wall_gain * facing * facing
                        } else {
                            0.4 * wall_gain * facing * facing
                        };
                        echo += strength * wall;
                    }
                }
                for d in scene.distractor_sections() {
                    let r2 = norm_radius2(&d.sec, xi, z);
                    if r2 < 2.0 {
                        let r = r2.sqrt();
                        let dblur = 0.08 + 0.6 * (1.0 - d.sec.rho).powi(2);
                        let inside = smoothstep(1.0 + dblur, 1.0 - dblur, r);
                        let wall = (-((r - 1.0) / (dblur + 0.06)).powi(2)).exp();
                        if d.shadowing {
                            // Bright where the beam first meets it, dark (shadow) behind.
                            let front = (-(z - d.sec.z) / (d.sec.h * r.max(1e-6))).max(0.0);
                            echo = echo * (1.0 - inside) + CALCIFIED_ECHO * inside;
                            echo += 6.0 * wall * d.sec.rho * front;
                            decay = decay * (1.0 - inside) + k_calc * inside;
                        } else {
                            let fluid = CYST_FLUID_ECHO + 0.5 * (1.0 - d.sec.rho).powi(2);
                            echo = echo * (1.0 - inside) + fluid * inside;
                            echo += 1.2 * d.sec.rho * wall;
                            decay *= 1.0 - (1.0 - FLUID_ATTENUATION) * inside;
                        }
                    }
                }
                // Two-way attenuation up to the middle of this sample, then the echo, speckle
                // and noise; the rest of the sample's attenuation applies to what lies behind.
                log_amp -= decay;
                let tgc = 2.0 * k_tissue * (k as f64 + 0.5);
                let amp = (log_amp + tgc).exp() * echo;
                log_amp -= decay;
                let idx = row + k;
                let (re, im) = (self.re[idx] as f64, self.im[idx] as f64);
                let speckle_power = 0.5 * (re * re + im * im);
                let incoherent = noise_gain + clutter;
                noise_gain *= noise_step;
                clutter *= clutter_step;
                let noise = -(1.0 - rng.random::<f64>()).ln() * incoherent;
                let coherent = amp * amp + ring_amp * ring_amp;
                let power = coherent * speckle_power + noise + 1e-12;
                let db = 10.0 * power.log10() + gain_db;
                self.level[idx] = ((db - black_db) * scale).clamp(0.0, 255.0) as f32;
            }
        }
    }
}

/// sin and cos of an angle advanced by a fixed step (a rotation), to avoid trigonometry in the
/// per-sample loop.
struct Rotation {
    sin: f64,
    cos: f64,
    step_sin: f64,
    step_cos: f64,
}

impl Rotation {
    fn new(start: f64, step: f64) -> Self {
        let (sin, cos) = start.sin_cos();
        let (step_sin, step_cos) = step.sin_cos();
        Self {
            sin,
            cos,
            step_sin,
            step_cos,
        }
    }

    #[inline]
    fn step(&mut self) {
        let sin = self.sin * self.step_cos + self.cos * self.step_sin;
        self.cos = self.cos * self.step_cos - self.sin * self.step_sin;
        self.sin = sin;
    }
}

/// Normalised squared radius of (xi, z) in a section's ellipse.
#[inline]
fn norm_radius2(sec: &Section, xi: f64, z: f64) -> f64 {
    let dx = (xi - sec.e) / sec.w;
    let dz = (z - sec.z) / sec.h;
    dx * dx + dz * dz
}

/// Smooth step from 0 at `edge0` to 1 at `edge1` (either order).
#[inline]
fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// An approximately standard normal value from the four bytes of `bits` (sum of four uniforms).
#[inline]
fn irwin_hall4(bits: u32) -> f32 {
    let s = (bits & 0xff) + ((bits >> 8) & 0xff) + ((bits >> 16) & 0xff) + (bits >> 24);
    // Mean 4 * 127.5, variance 4 * (256^2 - 1) / 12.
    (s as f32 - 510.0) / 147.8
}

/// Separable box blur in place, `half_s` along samples and `half_b` across beams, renormalised
/// to keep unit variance for white input.
fn box_blur(buf: &mut [f32], tmp: &mut [f32], nb: usize, ns: usize, half_s: usize, half_b: usize) {
    if half_s > 0 {
        let norm = 1.0 / ((2 * half_s + 1) as f32).sqrt();
        for j in 0..nb {
            let row = &buf[j * ns..(j + 1) * ns];
            let out = &mut tmp[j * ns..(j + 1) * ns];
            for (k, o) in out.iter_mut().enumerate() {
                let lo = k.saturating_sub(half_s);
                let hi = (k + half_s + 1).min(ns);
                let sum: f32 = row[lo..hi].iter().sum();
                *o = sum * norm;
            }
        }
        buf.copy_from_slice(tmp);
    }
    if half_b > 0 {
        let norm = 1.0 / ((2 * half_b + 1) as f32).sqrt();
        for j in 0..nb {
            let lo = j.saturating_sub(half_b);
            let hi = (j + half_b + 1).min(nb);
            let out = &mut tmp[j * ns..(j + 1) * ns];
            out.fill(0.0);
            for jj in lo..hi {
                for (o, v) in out.iter_mut().zip(&buf[jj * ns..(jj + 1) * ns]) {
                    *o += v;
                }
            }
            for o in out.iter_mut() {
                *o *= norm;
            }
        }
        buf.copy_from_slice(tmp);
    }
}
