//! RGB-D frame monitor: a missing frame, and image noise from the roughness of each frame.
//!
//! Rendered debris is smooth shading on a black sky, so the horizontal second difference of the
//! luminance is near zero on most pixels. Its mean, each term clipped at [`CLIP`], is the
//! monitor's score: object edges and glints are a small share of the pixels, and the sparse white
//! speckle of a radiation spike adds at most three times its share times the clip (a pixel
//! enters three second differences). Additive pixel noise of
//! σ ≥ 0.2 lifts every pixel's term to the clip.

use super::MISSING_SCORE;
use crate::frame::RgbdImage;

/// Largest contribution of one pixel, RGB units.
pub const CLIP: f32 = 0.05;

/// The RGB-D channel's score: the clipped mean |luminance second difference| of the frame, RGB
/// units; a missing frame, or one that cannot be scored, scores [`MISSING_SCORE`].
#[derive(Debug, Clone, Default)]
pub struct CameraMonitor {
    last: f32,
}

impl CameraMonitor {
    /// Scores the latest frame; a frame is scored once, on the cycle it arrives.
    pub fn score(&mut self, image: &RgbdImage, fresh: bool) -> f32 {
        if !image.valid {
            self.last = MISSING_SCORE;
        } else if fresh {
            // A frame that cannot be scored (wrong size) is no evidence of a healthy camera.
            self.last = roughness(image).unwrap_or(MISSING_SCORE);
        }
        self.last
    }
}

/// Three times the luminance (the division is done once per frame, not per pixel).
fn luminance3(px: &[f32; 4]) -> f32 {
    px[0] + px[1] + px[2]
}

/// Mean of min(|L[u+1] − 2 L[u] + L[u−1]|, [`CLIP`]) along every row; `None` for a frame under
/// 3 pixels wide, without rows, or whose pixel count does not match its size. A non-finite pixel counts as the
/// clip.
pub fn roughness(image: &RgbdImage) -> Option<f32> {
    let (w, h) = (image.width, image.height);
    if w < 3 || h == 0 || w.checked_mul(h) != Some(image.pixels.len()) {
        return None;
    }
    let (mut sum, mut n) = (0.0f64, 0u64);
    for row in image.pixels.chunks_exact(w) {
        // Each pixel's luminance once, rolled through the three-pixel window; a row's sum in
        // eight f32 lanes (≤ 192 terms of ≤ 0.05; eight, so the adds do not wait on each
        // other), the frame's in f64.
        let clip3 = 3.0 * CLIP;
        let (mut a, mut b) = (luminance3(&row[0]), luminance3(&row[1]));
        let mut lanes = [0.0f32; 8];
        for (i, px) in row[2..].iter().enumerate() {
            let c = luminance3(px);
            let d = (c - 2.0 * b + a).abs();
            lanes[i & 7] += if d.is_finite() { d.min(clip3) } else { clip3 };
            (a, b) = (b, c);
        }
        sum += f64::from(lanes.iter().sum::<f32>()) / 3.0;
        n += (w - 2) as u64;
    }
    Some((sum / n as f64) as f32)
}
