//! The classical dipole diffusion profile of Jensen, Marschner, Levoy and
//! Hanrahan, "A Practical Model for Subsurface Light Transport" (SIGGRAPH
//! 2001), eq. 4-5: the diffuse reflectance Rd(r) of a semi-infinite
//! homogeneous medium at distance r from where light enters.

/// Scattering coefficients of one material, per colour channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Medium {
    /// Absorption coefficient sigma_a (1/mm).
    pub sigma_a: f64,
    /// Reduced scattering coefficient sigma_s' (1/mm).
    pub sigma_s_prime: f64,
    /// Relative index of refraction eta.
    pub eta: f64,
}

impl Medium {
    /// Rd(r) in 1/mm^2 for r in mm.
    pub fn rd(&self, r: f64) -> f64 {
        let sigma_t = self.sigma_a + self.sigma_s_prime;
        let alpha = self.sigma_s_prime / sigma_t;
        let sigma_tr = (3.0 * self.sigma_a * sigma_t).sqrt();
        // diffuse Fresnel reflectance (Jensen et al., after Egan and Hilgeman)
        let eta = self.eta;
        let fdr = -1.440 / (eta * eta) + 0.710 / eta + 0.668 + 0.0636 * eta;
        let a = (1.0 + fdr) / (1.0 - fdr);
        let zr = 1.0 / sigma_t;
        let zv = zr * (1.0 + 4.0 * a / 3.0);
        let dr = (r * r + zr * zr).sqrt();
        let dv = (r * r + zv * zv).sqrt();
        let term = |z: f64, d: f64| z * (sigma_tr * d + 1.0) * (-sigma_tr * d).exp() / (d * d * d);
        alpha / (4.0 * std::f64::consts::PI) * (term(zr, dr) + term(zv, dv))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn falls_off_with_distance_and_conserves_less_than_the_albedo() {
        let marble = Medium {
            sigma_a: 0.0021,
            sigma_s_prime: 2.19,
            eta: 1.3,
        };
        let mut prev = f64::INFINITY;
        let mut total = 0.0;
        // integral of Rd over the plane, 2 pi r Rd(r) dr, up to 200 mm
        let dr = 0.001;
        for i in 0..200_000 {
            let r = (i as f64 + 0.5) * dr;
            let v = marble.rd(r);
            assert!(v > 0.0 && v <= prev);
            prev = v;
            total += 2.0 * std::f64::consts::PI * r * v * dr;
        }
        // the total diffuse reflectance is below the reduced albedo
        let albedo = 2.19 / (2.19 + 0.0021);
        assert!(total > 0.5 && total < albedo, "{total}");
    }
}
