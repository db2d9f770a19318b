//! Valves that track the constant-speed path: each moving cylinder's valve switched, at
//! every step, toward its change's target or back to its start, by where the cylinder is
//! against a common, slow reference.
//!
//! Why: switched once at the command, a change's cylinders race to their ends at
//! different times and the 20-module arm's inertia whips it off the planned path (a
//! single base cylinder: 641 mm). One switch per valve (`twin::schedule`) or one brake
//! window per valve (`twin::brake`) cannot keep many cylinders together: held and moving
//! cylinders are driven end to end by the arm. Switching every valve on its cylinder's
//! measured position can: every moving cylinder follows the same stroke fraction, a
//! smoothstep in time over [`Tracking::duration_s`] (zero speed at both ends), within a
//! band, and the arm moves along the path it was planned on, slowly. This is closed
//! loop: on a rig it needs each cylinder's position, as `--on-arrival` commanding does
//! to see that a change has ended. In the twin the law is deterministic, so the valve
//! switches it makes ([`Tracker::switches`]) replay the same motion open loop.

use serde::Serialize;

use super::Twin;
use super::replay::commanded_lengths_m;
use crate::kinematics::Code;

/// The tracking law's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tracking {
    /// The reference's duration from the command, s: after it every valve stays on the
    /// target and the change ends as any other (arrival, or the period).
    pub duration_s: f64,
    /// A valve is switched when its cylinder is more than this fraction of the stroke
    /// ahead of (back to the start) or behind (to the target) the reference.
    pub band: f64,
    /// The least time between two switches of one valve, s.
    pub dwell_s: f64,
    /// The position compared is predicted this many valve delays ahead at the
    /// cylinder's rate (what the valve's delay lets through before a switch acts).
    pub lead_delays: f64,
}

impl Tracking {
    /// The settings measured on the counterbalanced 20-module arm's plans (README,
    /// "Valves that track the path"): 5 s, 2 % of the stroke, 20 ms, 3 delays.
    pub const DEFAULT: Tracking = Tracking {
        duration_s: 5.0,
        band: 0.02,
        dwell_s: 0.02,
        lead_delays: 3.0,
    };

    /// One line for reports.
    pub fn describe(&self) -> String {
        format!(
            "track (every moving cylinder's valve switched at each step to follow a smoothstep of its stroke over {} s, within {} % of the stroke, at least {} ms between switches, positions {} valve delays ahead)",
            self.duration_s,
            self.band * 100.0,
            self.dwell_s * 1e3,
            self.lead_delays
        )
    }
}

/// The reference's stroke fraction at `elapsed_s` of `duration_s`: 3x^2 - 2x^3.
pub fn reference_fraction(elapsed_s: f64, duration_s: f64) -> f64 {
    let x = (elapsed_s / duration_s).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// One change's tracking: made at its command, driven before every step.
#[derive(Debug, Clone)]
pub struct Tracker {
    law: Tracking,
    from_m: Vec<f64>,
    to_m: Vec<f64>,
    /// Valve `i` on the target (true) or back on the start.
    forward: Vec<bool>,
    last_switch_s: Vec<f64>,
    switches: usize,
}

impl Tracker {
    /// The tracking of `from -> to` on `twin`'s model; every valve starts on the target
    /// (the change's command switches them there).
    pub fn new(law: Tracking, twin: &Twin, from: &Code, to: &Code) -> Self {
        let model = twin.model();
        let n = model.cylinders().len();
        Self {
            law,
            from_m: commanded_lengths_m(model, from),
            to_m: commanded_lengths_m(model, to),
            forward: vec![true; n],
            last_switch_s: vec![f64::NEG_INFINITY; n],
            switches: 0,
        }
    }

    /// Switch the valves for `elapsed_s` after the command: each moving cylinder's
    /// position (predicted [`Tracking::lead_delays`] valve delays ahead) against the
    /// reference; after the reference every valve back on the target.
    pub fn drive(&mut self, twin: &mut Twin, from: &Code, to: &Code, elapsed_s: f64) {
        let p = *twin.model().params();
        let lead_s = self.law.lead_delays * p.valve_delay_s;
        let s = reference_fraction(elapsed_s, self.law.duration_s);
        let over = elapsed_s >= self.law.duration_s;
        for i in 0..self.forward.len() {
            let (a, b) = (self.from_m[i], self.to_m[i]);
            if a == b {
                continue;
            }
            let go = if over {
                true
            } else {
                let r = twin.cylinder_length(i);
                let travel_m = (b - a).abs();
                let done_m = (r.length_m + lead_s * r.rate_m_per_s - a) * (b - a).signum();
                let want_m = s * travel_m;
                let band_m = self.law.band * p.stroke_m;
                if done_m < want_m - band_m {
                    true
                } else if done_m > want_m + band_m {
                    false
                } else {
                    self.forward[i]
                }
            };
            if go != self.forward[i]
                && (over || elapsed_s - self.last_switch_s[i] >= self.law.dwell_s)
            {
                twin.command_cylinder(i, if go { to } else { from });
                self.forward[i] = go;
                self.last_switch_s[i] = elapsed_s;
                self.switches += 1;
            }
        }
    }

    /// Valve switches made so far (both ways).
    pub fn switches(&self) -> usize {
        self.switches
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_starts_and_ends_at_rest() {
        assert_eq!(reference_fraction(0.0, 5.0), 0.0);
        assert_eq!(reference_fraction(2.5, 5.0), 0.5);
        assert_eq!(reference_fraction(5.0, 5.0), 1.0);
        assert_eq!(reference_fraction(9.0, 5.0), 1.0);
        // The slope at the ends is zero, 1.5 / duration in the middle.
        let slope =
            |t: f64| (reference_fraction(t + 1e-6, 5.0) - reference_fraction(t, 5.0)) / 1e-6;
        assert!(slope(0.0) < 1e-5 && slope(5.0 - 1e-6) < 1e-5);
        assert!((slope(2.5) - 0.3).abs() < 1e-5);
    }
}
