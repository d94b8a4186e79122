//! Survey trajectories in the horizontal plane: a forward-looking meandering transect and downward-looking
//! lawnmower lanes. Heights come later from the scene (altitude above its seafloor).
//!
//! Angles: headings are counter-clockwise from +x (east); pitch is the downward tilt of the optical axis below
//! the horizon.

use serde::{Deserialize, Serialize};

use crate::error::SynthError;
use crate::noise::{hash_unit, hash64};

/// Vehicle speed (m/s), FLSea-like.
pub const DEFAULT_SPEED_MPS: f64 = 0.3;
/// Frame rate (Hz), FLSea-like.
pub const DEFAULT_RATE_HZ: f64 = 10.0;
/// Forward-looking pitch range (degrees below the horizon).
pub const FORWARD_PITCH_DEG: (f64, f64) = (10.0, 40.0);
/// Altitude range above the seafloor (metres).
pub const ALTITUDE_M: (f64, f64) = (1.0, 3.0);
/// Lawnmower lane length (metres).
pub const LANE_LENGTH_M: f64 = 15.0;
/// Lawnmower lane spacing (metres).
pub const LANE_SPACING_M: f64 = 1.5;
/// Integration steps per frame of the arc-length parametrisation.
const ARC_SUBSTEPS: usize = 8;

/// How the camera moves and looks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Motion {
    /// Forward-looking transect, pitched down 10–40°, smooth yaw.
    Forward,
    /// Downward-looking lawnmower lanes.
    Lanes,
}

/// Where the camera is at one frame, before the scene gives it a height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackPoint {
    /// East (metres).
    pub x: f64,
    /// North (metres).
    pub y: f64,
    /// Direction of travel (radians).
    pub heading_rad: f64,
    /// Downward pitch (radians); `None` looks straight down with the image top along the heading.
    pub pitch_rad: Option<f64>,
    /// Height above the seafloor's large-scale surface (metres).
    pub altitude_m: f64,
}

/// A planned trajectory.
#[derive(Clone, Debug)]
pub struct Track {
    /// Per-frame points.
    pub points: Vec<TrackPoint>,
    motion: Motion,
    along: (f64, f64),
    meander: [f64; 4],
    phases: [f64; 4],
}

impl Track {
    /// Plans `frames` frames at `speed_mps` and `rate_hz`, seeded.
    pub fn plan(motion: Motion, frames: usize, speed_mps: f64, rate_hz: f64, seed: u64) -> Result<Self, SynthError> {
        if !(speed_mps > 0.0 && speed_mps <= 5.0) {
            return Err(SynthError::InvalidParameter {
                name: "speed",
                value: format!("{speed_mps} m/s"),
                expected: "more than 0 and at most 5 m/s".into(),
            });
        }
        if !(rate_hz > 0.0 && rate_hz <= 1000.0) {
            return Err(SynthError::InvalidParameter {
                name: "frame rate",
                value: format!("{rate_hz} Hz"),
                expected: "more than 0 and at most 1000 Hz".into(),
            });
        }
        let draw = |k: u64| hash_unit(hash64(seed ^ 0x7472_6163_6b00 ^ k));
        let heading0 = draw(0) * std::f64::consts::TAU;
        let along = (heading0.cos(), heading0.sin());
        let meander = [1.0 + draw(1), 20.0 + 15.0 * draw(2), 0.3 + 0.3 * draw(3), 7.0 + 5.0 * draw(4)];
        let phases = std::array::from_fn(|k| draw(5 + k as u64) * std::f64::consts::TAU);
        let (pitch_lo, pitch_hi) = FORWARD_PITCH_DEG;
        let pitch0 = (pitch_lo + 5.0) + (pitch_hi - pitch_lo - 10.0) * draw(9);
        let altitude0 = match motion {
            Motion::Forward => 1.5 + draw(10),
            Motion::Lanes => 2.0 + 0.8 * draw(10),
        };
        let mut track = Self { points: Vec::with_capacity(frames), motion, along, meander, phases };
        let step = speed_mps / rate_hz;
        // Along-track distance of the forward transect, advanced so that the arc length per frame is `step`.
        let mut along_m = 0.0;
        for frame in 0..frames {
            let s = frame as f64 * step;
            if motion == Motion::Forward && frame > 0 {
                for _ in 0..ARC_SUBSTEPS {
                    along_m += step / ARC_SUBSTEPS as f64 / (1.0 + track.centreline_slope(along_m).powi(2)).sqrt();
                }
            }
            let tau = std::f64::consts::TAU;
            let altitude_m = match motion {
                Motion::Forward => altitude0 + 0.4 * (tau * s / 13.0 + phases[2]).sin(),
                Motion::Lanes => altitude0 + 0.15 * (tau * s / 11.0 + phases[2]).sin(),
            };
            let (a, l, heading_rel, pitch_rad) = match motion {
                Motion::Forward => {
                    let slope = track.centreline_slope(along_m);
                    let pitch = pitch0 + 4.0 * (tau * s / 9.0 + phases[3]).sin();
                    (along_m, track.centreline(along_m), slope.atan(), Some(pitch.to_radians()))
                }
                Motion::Lanes => {
                    let (a, l, h) = lawnmower(s);
                    (a, l, h, None)
                }
            };
            let (x, y) = track.to_world(a, l);
            let heading_rad = heading0 + heading_rel;
            track.points.push(TrackPoint { x, y, heading_rad, pitch_rad, altitude_m });
        }
        Ok(track)
    }

    /// The motion kind.
    pub fn motion(&self) -> Motion {
        self.motion
    }

    /// World `(x, y)` of along-track distance `a` and lateral offset `l` (to the left of travel).
    pub fn to_world(&self, a: f64, l: f64) -> (f64, f64) {
        let (ex, ey) = self.along;
        (a * ex - l * ey, a * ey + l * ex)
    }

    /// Along-track distance and lateral offset of world `(x, y)`.
    pub fn to_track(&self, x: f64, y: f64) -> (f64, f64) {
        let (ex, ey) = self.along;
        (x * ex + y * ey, -x * ey + y * ex)
    }

    /// The lateral offset of the route's centre line at along-track distance `a` (the meander of a forward
    /// transect; the middle of the lanes).
    pub fn centreline(&self, a: f64) -> f64 {
        match self.motion {
            Motion::Forward => {
                let [a1, l1, a2, l2] = self.meander;
                let tau = std::f64::consts::TAU;
                a1 * (tau * a / l1 + self.phases[0]).sin() + a2 * (tau * a / l2 + self.phases[1]).sin()
            }
            Motion::Lanes => LANE_SPACING_M * 0.5 * lanes_needed(self.points.len()) as f64,
        }
    }

    fn centreline_slope(&self, a: f64) -> f64 {
        let [a1, l1, a2, l2] = self.meander;
        let tau = std::f64::consts::TAU;
        a1 * tau / l1 * (tau * a / l1 + self.phases[0]).cos() + a2 * tau / l2 * (tau * a / l2 + self.phases[1]).cos()
    }
}

fn lanes_needed(frames: usize) -> usize {
    let per_lane =
        (LANE_LENGTH_M + std::f64::consts::PI * LANE_SPACING_M / 2.0) / (DEFAULT_SPEED_MPS / DEFAULT_RATE_HZ);
    (frames as f64 / per_lane).ceil().max(1.0) as usize
}

/// Along-track distance, lateral offset and relative heading at arc length `s` of the lawnmower pattern.
fn lawnmower(s: f64) -> (f64, f64, f64) {
    let radius = LANE_SPACING_M / 2.0;
    let turn = std::f64::consts::PI * radius;
    let period = LANE_LENGTH_M + turn;
    let lane = (s / period).floor();
    let within = s - lane * period;
    let outbound = (lane as i64) % 2 == 0;
    let lateral0 = lane * LANE_SPACING_M;
    if within < LANE_LENGTH_M {
        let a = if outbound { within } else { LANE_LENGTH_M - within };
        (a, lateral0, if outbound { 0.0 } else { std::f64::consts::PI })
    } else {
        let phi = (within - LANE_LENGTH_M) / radius;
        let centre_l = lateral0 + radius;
        if outbound {
            (LANE_LENGTH_M + radius * phi.sin(), centre_l - radius * phi.cos(), phi)
        } else {
            (-radius * phi.sin(), centre_l - radius * phi.cos(), std::f64::consts::PI - phi)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_track_keeps_speed_pitch_and_altitude_in_range() {
        let track = Track::plan(Motion::Forward, 400, DEFAULT_SPEED_MPS, DEFAULT_RATE_HZ, 5).unwrap();
        for w in track.points.windows(2) {
            let d = ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt();
            assert!((0.0299..0.0301).contains(&d), "step {d}");
            let dh = (w[1].heading_rad - w[0].heading_rad).abs();
            assert!(dh < 0.02, "smooth yaw: {dh}");
        }
        for p in &track.points {
            let pitch = p.pitch_rad.unwrap().to_degrees();
            assert!((10.0..=40.0).contains(&pitch), "{pitch}");
            assert!((ALTITUDE_M.0..=ALTITUDE_M.1).contains(&p.altitude_m));
        }
    }

    #[test]
    fn lanes_are_continuous_and_look_down() {
        let track = Track::plan(Motion::Lanes, 1200, DEFAULT_SPEED_MPS, DEFAULT_RATE_HZ, 5).unwrap();
        for w in track.points.windows(2) {
            let d = ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt();
            assert!(d < 0.0301, "step {d}");
            assert!(w[0].pitch_rad.is_none());
        }
        let (_, last_l) = track.to_track(track.points[1199].x, track.points[1199].y);
        assert!(last_l > LANE_SPACING_M * 0.9, "the second lane is reached: {last_l}");
    }
}
