//! One point's diffusion profile fitted with the classical dipole (Jensen
//! et al. 2001, the simulator's [`crate::simulate::dipole`]): the reduced
//! albedo α' = σs'/σt' and extinction σt' = σa + σs' whose dipole, sampled
//! at each pixel centre of the window, is nearest the point's row in least
//! squares. Distances are in pixels, so σt' is per pixel and the dipole's
//! value at distance r is the fraction of light leaving one pixel (the
//! dipole's Rd scales as σ², so a pixel of side p and σ in 1/mm give the
//! same values as σ·p per pixel).
//!
//! The fit starts at the best of a 16 × 16 grid of (α', σt') and is refined
//! by Levenberg–Marquardt in (logit α', ln σt'). Offsets whose exit point
//! lies off the sample are left out (no light is measured there).

use crate::simulate::dipole::Medium;

/// A fitted profile.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Fit {
    /// Reduced albedo σs'/σt'.
    pub albedo: f64,
    /// σt' in 1/pixel.
    pub sigma_t: f64,
    /// The dipole's total diffuse reflectance over the whole plane.
    pub reflectance: f64,
    /// ‖fit − data‖ / ‖data‖ over the window's valid offsets.
    pub relative_error: f64,
}

impl Fit {
    /// The mean free path 1/σt', in pixels.
    pub fn mfp(&self) -> f64 {
        if self.sigma_t > 0.0 {
            1.0 / self.sigma_t
        } else {
            0.0
        }
    }

    /// The diffusion length 1/σtr = 1/(σt' √(3 (1 − α'))), in pixels: how
    /// far light spreads (what Cycles' subsurface radius stands for).
    pub fn diffusion_length(&self) -> f64 {
        let s = self.sigma_t * (3.0 * (1.0 - self.albedo)).max(0.0).sqrt();
        if s > 0.0 { 1.0 / s } else { 0.0 }
    }
}

/// The grid the fit starts from: logit α' and ln σt' (1/pixel).
const LOGIT_RANGE: (f64, f64) = (-2.0, 11.5);
const LN_SIGMA_RANGE: (f64, f64) = (-4.6, 3.0);
const GRID: usize = 16;

/// A window's offsets from its centre, in pixels.
#[derive(Clone, Debug)]
pub struct Window {
    pub kh: usize,
    pub kw: usize,
    /// The distinct distances of the offsets from the centre (a window's
    /// symmetry makes them several times fewer than the offsets)...
    radius: Vec<f64>,
    /// ...and which of them each offset (window order) is at.
    which: Vec<usize>,
    /// The dipole at each distance, on the starting grid (GRID x GRID).
    grid: Vec<Vec<f64>>,
    eta: f64,
}

fn medium(logit: f64, ln_sigma: f64, eta: f64) -> Medium {
    let albedo = 1.0 / (1.0 + (-logit).exp());
    let sigma_t = ln_sigma.exp();
    Medium {
        sigma_a: (1.0 - albedo) * sigma_t,
        sigma_s_prime: albedo * sigma_t,
        eta,
    }
}

fn grid_value(i: usize, range: (f64, f64)) -> f64 {
    range.0 + (range.1 - range.0) * i as f64 / (GRID - 1) as f64
}

impl Window {
    /// The window of `kh` × `kw` offsets, for material of index `eta`.
    pub fn new(kh: usize, kw: usize, eta: f64) -> Self {
        // squared distances are integers: the distinct ones, exactly
        let squared: Vec<i64> = (0..kh * kw)
            .map(|i| {
                let dy = (i / kw) as i64 - (kh / 2) as i64;
                let dx = (i % kw) as i64 - (kw / 2) as i64;
                dy * dy + dx * dx
            })
            .collect();
        let mut distinct = squared.clone();
        distinct.sort_unstable();
        distinct.dedup();
        let which = squared
            .iter()
            .map(|d| distinct.binary_search(d).expect("listed"))
            .collect();
        let radius = distinct.iter().map(|&d| (d as f64).sqrt()).collect();
        let mut w = Window {
            kh,
            kw,
            radius,
            which,
            grid: Vec::new(),
            eta,
        };
        w.grid = (0..GRID * GRID)
            .map(|g| {
                let (a, b) = (
                    grid_value(g / GRID, LOGIT_RANGE),
                    grid_value(g % GRID, LN_SIGMA_RANGE),
                );
                w.model(a, b)
            })
            .collect();
        w
    }

    /// The dipole at each distinct distance, for (logit α', ln σt').
    fn model(&self, logit: f64, ln_sigma: f64) -> Vec<f64> {
        let m = medium(logit, ln_sigma, self.eta);
        self.radius.iter().map(|&r| m.rd(r)).collect()
    }

    /// Fits one channel's window `values` (window order); `valid[i]` says
    /// whether offset i was measured.
    pub fn fit(&self, values: &[f64], valid: &[bool]) -> Fit {
        let norm2: f64 = values
            .iter()
            .zip(valid)
            .filter(|(_, v)| **v)
            .map(|(x, _)| x * x)
            .sum();
        if norm2 <= 0.0 {
            return Fit::default();
        }
        let which = &self.which;
        let sse = |model: &[f64]| -> f64 {
            values
                .iter()
                .zip(valid)
                .zip(which)
                .filter(|((_, v), _)| **v)
                .map(|((x, _), &k)| (model[k] - x) * (model[k] - x))
                .sum()
        };
        let start = (0..self.grid.len())
            .min_by(|&i, &j| sse(&self.grid[i]).total_cmp(&sse(&self.grid[j])))
            .expect("a grid");
        let mut p = [
            grid_value(start / GRID, LOGIT_RANGE),
            grid_value(start % GRID, LN_SIGMA_RANGE),
        ];
        let mut current = sse(&self.model(p[0], p[1]));
        let mut lambda = 1e-3;
        for _ in 0..40 {
            let base = self.model(p[0], p[1]);
            let h = 1e-6;
            let jac: Vec<[f64; 2]> = {
                let da = self.model(p[0] + h, p[1]);
                let db = self.model(p[0], p[1] + h);
                (0..base.len())
                    .map(|k| [(da[k] - base[k]) / h, (db[k] - base[k]) / h])
                    .collect()
            };
            // normal equations of the valid offsets
            let (mut a, mut g) = ([[0.0f64; 2]; 2], [0.0f64; 2]);
            for i in (0..values.len()).filter(|&i| valid[i]) {
                let k = which[i];
                let r = base[k] - values[i];
                for u in 0..2 {
                    g[u] += jac[k][u] * r;
                    for v in 0..2 {
                        a[u][v] += jac[k][u] * jac[k][v];
                    }
                }
            }
            let mut improved = false;
            for _ in 0..12 {
                let (a00, a11) = (a[0][0] * (1.0 + lambda), a[1][1] * (1.0 + lambda));
                let det = a00 * a11 - a[0][1] * a[1][0];
                if det.abs() < f64::MIN_POSITIVE || !det.is_finite() {
                    lambda *= 10.0;
                    continue;
                }
                let step = [
                    -(a11 * g[0] - a[0][1] * g[1]) / det,
                    -(a00 * g[1] - a[1][0] * g[0]) / det,
                ];
                let q = [
                    (p[0] + step[0]).clamp(-6.0, 20.0),
                    (p[1] + step[1]).clamp(-9.0, 6.0),
                ];
                let e = sse(&self.model(q[0], q[1]));
                if e < current {
                    // converged: the error or the parameters stopped moving
                    let gain = (current - e) / current.max(f64::MIN_POSITIVE);
                    let moved = (q[0] - p[0]).abs().max((q[1] - p[1]).abs());
                    p = q;
                    current = e;
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = gain > 1e-12 && moved > 1e-9;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        let m = medium(p[0], p[1], self.eta);
        let albedo = m.sigma_s_prime / (m.sigma_a + m.sigma_s_prime);
        Fit {
            albedo,
            sigma_t: m.sigma_a + m.sigma_s_prime,
            reflectance: total_reflectance(albedo, self.eta),
            relative_error: (current / norm2).sqrt(),
        }
    }
}

/// The dipole's diffuse reflectance integrated over the plane, for reduced
/// albedo `albedo` (Jensen and Buhler 2002, eq. 2, of the same dipole):
/// (α'/2) (1 + e^(-4/3 A √(3(1-α')))) e^(-√(3(1-α'))).
pub fn total_reflectance(albedo: f64, eta: f64) -> f64 {
    let fdr = -1.440 / (eta * eta) + 0.710 / eta + 0.668 + 0.0636 * eta;
    let a = (1.0 + fdr) / (1.0 - fdr);
    let s = (3.0 * (1.0 - albedo)).max(0.0).sqrt();
    albedo / 2.0 * (1.0 + (-4.0 / 3.0 * a * s).exp()) * (-s).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dipole_window_is_fitted_back_to_its_coefficients() {
        let w = Window::new(15, 15, 1.3);
        // marble's green channel at 0.5 mm pixels, and a skin-like one
        for (sa, ss) in [(0.0041 * 0.5, 2.62 * 0.5), (0.17 * 0.5, 0.88 * 0.5)] {
            let m = Medium {
                sigma_a: sa,
                sigma_s_prime: ss,
                eta: 1.3,
            };
            let values: Vec<f64> = w.which.iter().map(|&k| m.rd(w.radius[k])).collect();
            let fit = w.fit(&values, &vec![true; values.len()]);
            let (albedo, st) = (ss / (sa + ss), sa + ss);
            assert!(
                (fit.sigma_t / st - 1.0).abs() < 1e-4,
                "{fit:?} against {st}"
            );
            assert!(
                (fit.albedo - albedo).abs() < 1e-5,
                "{fit:?} against {albedo}"
            );
            assert!(fit.relative_error < 1e-5, "{fit:?}");
        }
    }
}
