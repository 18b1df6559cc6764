//! Sensor readings to hits.
//!
//! The model's observation is a hit count `h ∈ {0..H-1}` per sniff: the number of odor
//! encounters while the robot stands in a cell (paper, section 2; `H` is the policy's number of
//! hit values, the last one lumping `h >= H-1`). A real sensor gives a stream of concentration
//! readings instead. Over one sniff window (`window_s` seconds from the first reading after the
//! robot stops) the readings become one count:
//!
//! - `count` (default): the number of readings above `threshold_ppm`, as MAPIRlab's source
//!   localisation counts detections (its default threshold is 0.1 ppm);
//! - `mean`: `floor(mean / quantum_ppm)`, the window's mean concentration quantised;
//!
//! either clipped to `H-1`.
//!
//! "Source found" ends the search, so it never rests on one reading (a spike, a glitch): a
//! window says so when at least [`FOUND_READINGS`] of its readings, and at least half of
//! them (its median), are at or above `found_ppm`. A window whose readings so far would say
//! so but are fewer than that is kept open until it has them, whatever `window_s` says. A
//! reading above [`MAX_PLAUSIBLE_PPM`] (one million ppm is the pure gas) is no concentration
//! at all: it is rejected and counted.
//!
//! Readings are converted to ppm as MAPIRlab does: `UNITS_PPM` as is, `UNITS_PPB / 1000`,
//! `UNITS_OHM` (metal-oxide) as `(raw / 50000 / calib_a)^(1 / calib_b)`. `std_msgs/Float32`
//! readings are taken as ppm. Anything that cannot be a concentration is rejected and counted,
//! never fed to the belief.

use serde::{Deserialize, Serialize};

use crate::msgs::{GasSensor, Header, Time, units};

/// Readings at or above `found_ppm` that "source found" needs, at least half of a window's.
pub const FOUND_READINGS: usize = 3;

/// The largest concentration a reading can be: 10⁶ ppm is 100 % of the gas. A reading above
/// it is a sensor or driver fault, rejected ([`Rejection::Implausible`]).
pub const MAX_PLAUSIBLE_PPM: f64 = 1e6;

/// How a window's readings become a hit count.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum HitRule {
    /// Readings above `threshold_ppm`.
    Count,
    /// `floor(mean / quantum_ppm)`.
    Mean,
}

/// The hit-mapping parameters (units in the names; a missing field takes its default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HitConfig {
    /// Sniff window length, seconds, from the first reading after the robot stopped; 0 makes
    /// every reading (after `min_readings`) one sniff, for drivers that integrate themselves.
    pub window_s: f64,
    /// Fewest valid readings a window needs; a shorter window is extended until it has them.
    pub min_readings: u32,
    /// How readings become hits.
    pub rule: HitRule,
    /// `count`: a reading above this many ppm is a hit.
    pub threshold_ppm: f64,
    /// `mean`: ppm per hit.
    pub quantum_ppm: f64,
    /// Readings at or above this many ppm say the source is here (see the module docs for
    /// how many must).
    pub found_ppm: f64,
    /// If not empty, GasSensor readings must carry this `header.frame_id`.
    pub sensor_frame: String,
    /// Readings down to this many ppm below zero count as 0 (PIDs read slightly negative in
    /// clean air after their baseline correction); lower ones are rejected.
    pub negative_tolerance_ppm: f64,
}

impl Default for HitConfig {
    fn default() -> Self {
        HitConfig {
            window_s: 2.0,
            min_readings: 1,
            rule: HitRule::Count,
            threshold_ppm: 0.1,
            quantum_ppm: 0.1,
            found_ppm: 100.0,
            sensor_frame: String::new(),
            negative_tolerance_ppm: 0.05,
        }
    }
}

impl HitConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> crate::error::Result<()> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        crate::error::ensure!(
            self.window_s.is_finite() && self.window_s >= 0.0,
            "sniff window must be >= 0 s, got {}",
            self.window_s
        );
        crate::error::ensure!(self.min_readings >= 1, "min_readings must be >= 1");
        crate::error::ensure!(
            self.threshold_ppm.is_finite() && self.threshold_ppm >= 0.0,
            "threshold must be a finite, non-negative ppm value"
        );
        crate::error::ensure!(positive(self.quantum_ppm), "quantum must be > 0 ppm");
        crate::error::ensure!(
            self.negative_tolerance_ppm.is_finite() && self.negative_tolerance_ppm >= 0.0,
            "negative tolerance must be a finite, non-negative ppm value"
        );
        crate::error::ensure!(
            self.found_ppm <= MAX_PLAUSIBLE_PPM,
            "found concentration ({} ppm) must be at most {MAX_PLAUSIBLE_PPM} ppm",
            self.found_ppm
        );
        crate::error::ensure!(
            self.found_ppm > self.threshold_ppm && !self.found_ppm.is_nan(),
            "found concentration ({} ppm) must exceed the hit threshold ({} ppm)",
            self.found_ppm,
            self.threshold_ppm
        );
        Ok(())
    }
}

/// Why a reading was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// NaN or infinite.
    NonFinite,
    /// A negative concentration.
    Negative,
    /// Units that are not a concentration (volts, amperes, ppm·m, unknown).
    Units,
    /// A metal-oxide reading whose calibration cannot be applied.
    Calibration,
    /// Stamped before the last accepted reading.
    StampBackwards,
    /// Another frame than the configured sensor frame.
    WrongFrame,
    /// Above [`MAX_PLAUSIBLE_PPM`]: no concentration.
    Implausible,
}

/// Counts of rejected inputs, by reason (published in the status, persisted across restarts).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// Readings accepted into a window.
    pub accepted: u64,
    /// Valid readings outside a sniff window (while moving, stalled or finished).
    pub ignored: u64,
    /// NaN or infinite readings.
    pub non_finite: u64,
    /// Negative concentrations.
    pub negative: u64,
    /// Readings in units that are not a concentration.
    pub units: u64,
    /// Unusable metal-oxide calibrations.
    pub calibration: u64,
    /// Readings stamped before the previous one.
    pub stamp_backwards: u64,
    /// Readings from another frame.
    pub wrong_frame: u64,
    /// Pose or odometry messages rejected (frame, non-finite, off the grid, stamp).
    pub pose_rejected: u64,
    /// Payloads that did not decode.
    pub malformed: u64,
    /// Observations impossible under the belief.
    pub impossible: u64,
    /// Times the sensor went silent for longer than the stall timeout.
    pub stalls: u64,
    /// Readings above [`MAX_PLAUSIBLE_PPM`].
    pub implausible: u64,
}

impl Counters {
    /// Books one rejection.
    pub fn reject(&mut self, why: Rejection) {
        let slot = match why {
            Rejection::NonFinite => &mut self.non_finite,
            Rejection::Negative => &mut self.negative,
            Rejection::Units => &mut self.units,
            Rejection::Calibration => &mut self.calibration,
            Rejection::StampBackwards => &mut self.stamp_backwards,
            Rejection::WrongFrame => &mut self.wrong_frame,
            Rejection::Implausible => &mut self.implausible,
        };
        *slot += 1;
    }

    /// All rejected sensor readings.
    pub fn rejected_readings(&self) -> u64 {
        self.non_finite
            + self.negative
            + self.units
            + self.calibration
            + self.stamp_backwards
            + self.wrong_frame
            + self.implausible
    }
}

/// A GasSensor reading in ppm, or why it is not one.
pub fn gas_sensor_ppm(msg: &GasSensor, config: &HitConfig) -> Result<f64, Rejection> {
    if !msg.raw.is_finite() {
        return Err(Rejection::NonFinite);
    }
    let ppm = match msg.raw_units {
        units::PPM => msg.raw,
        units::PPB => msg.raw / 1000.0,
        units::OHM => {
            let (a, b) = (msg.calib_a, msg.calib_b);
            if !(a.is_finite() && b.is_finite() && a > 0.0 && b != 0.0) || msg.raw <= 0.0 {
                return Err(Rejection::Calibration);
            }
            (msg.raw / 50_000.0 / a).powf(1.0 / b)
        }
        _ => return Err(Rejection::Units),
    };
    checked_ppm(ppm, config)
}

/// A Float32 reading (ppm), or why it is not one.
pub fn float_ppm(value: f32, config: &HitConfig) -> Result<f64, Rejection> {
    checked_ppm(f64::from(value), config)
}

fn checked_ppm(ppm: f64, config: &HitConfig) -> Result<f64, Rejection> {
    if !ppm.is_finite() {
        return Err(Rejection::NonFinite);
    }
    if ppm < -config.negative_tolerance_ppm {
        return Err(Rejection::Negative);
    }
    if ppm > MAX_PLAUSIBLE_PPM {
        return Err(Rejection::Implausible);
    }
    Ok(ppm.max(0.0))
}

/// Header checks: the sensor frame, and stamps that never go backwards (a zero stamp, which
/// drivers use for "unstamped", is not compared). A stamp is remembered only once its message
/// was accepted whole, so a rejected message cannot block the good ones after it.
#[derive(Clone, Debug, Default)]
pub struct StampGuard {
    last: Option<Time>,
    backwards_run: u32,
}

impl StampGuard {
    /// Whether `header` may be accepted (nothing is remembered yet).
    pub fn check(&mut self, header: &Header, frame: &str) -> Result<(), Rejection> {
        if !frame.is_empty() && header.frame_id != frame {
            return Err(Rejection::WrongFrame);
        }
        if header.stamp != Time::default() && self.last.is_some_and(|last| header.stamp < last) {
            self.backwards_run += 1;
            return Err(Rejection::StampBackwards);
        }
        Ok(())
    }

    /// Remembers the stamp of an accepted message.
    pub fn accept(&mut self, header: &Header) {
        self.backwards_run = 0;
        if header.stamp != Time::default() {
            self.last = Some(header.stamp);
        }
    }

    /// Messages rejected in a row for a stamp in the past.
    pub fn backwards_run(&self) -> u32 {
        self.backwards_run
    }

    /// Forgets the last stamp: the source's clock was reset.
    pub fn resync(&mut self) {
        *self = StampGuard::default();
    }
}

/// What one sniff window measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sniff {
    /// No source here: this many hits (already clipped to the model's range).
    Hits(usize),
    /// At least [`FOUND_READINGS`] readings, and half of the window's, reached `found_ppm`.
    Found,
}

/// One sniff window's readings (ppm).
#[derive(Clone, Debug, Default)]
pub struct Window {
    /// When the first reading arrived, ns.
    pub opened_ns: Option<u64>,
    readings: Vec<f64>,
}

impl Window {
    /// Adds a valid reading received at `now_ns`.
    pub fn push(&mut self, now_ns: u64, ppm: f64) {
        self.opened_ns.get_or_insert(now_ns);
        self.readings.push(ppm);
    }

    /// Readings so far.
    pub fn len(&self) -> usize {
        self.readings.len()
    }

    /// Whether no reading arrived yet.
    pub fn is_empty(&self) -> bool {
        self.readings.is_empty()
    }

    /// The mean concentration, ppm (0 for an empty window).
    pub fn mean_ppm(&self) -> f64 {
        if self.readings.is_empty() {
            return 0.0;
        }
        self.readings.iter().sum::<f64>() / self.readings.len() as f64
    }

    /// Readings at or above `found_ppm` so far, if they are at least half of the window's (its
    /// readings say "source here"); `None` otherwise.
    fn source_readings(&self, config: &HitConfig) -> Option<usize> {
        let at_source = self
            .readings
            .iter()
            .filter(|&&c| c >= config.found_ppm)
            .count();
        (!self.readings.is_empty() && 2 * at_source >= self.readings.len()).then_some(at_source)
    }

    /// Readings the window needs before it may close: `min_readings`, and, while its readings
    /// say "source here" with fewer than [`FOUND_READINGS`] at `found_ppm`, enough more for
    /// those to come: one reading never ends a search, and a window at the source is never
    /// closed as mere hits (which would rule the source's cell out) before it could confirm.
    /// Each reading then either confirms or outweighs, so the window closes.
    pub fn readings_needed(&self, config: &HitConfig) -> usize {
        let min = config.min_readings as usize;
        match self.source_readings(config) {
            Some(at_source) if at_source < FOUND_READINGS => {
                min.max(self.readings.len() + FOUND_READINGS - at_source)
            }
            _ => min,
        }
    }

    /// The window's observation under `config`, for a model with `hit_values` hit values.
    pub fn sniff(&self, config: &HitConfig, hit_values: usize) -> Sniff {
        if self
            .source_readings(config)
            .is_some_and(|at_source| at_source >= FOUND_READINGS)
        {
            return Sniff::Found;
        }
        let mean = self.mean_ppm();
        let raw = match config.rule {
            HitRule::Count => self
                .readings
                .iter()
                .filter(|&&c| c > config.threshold_ppm)
                .count(),
            // The mean is finite and non-negative (every reading is at most MAX_PLAUSIBLE_PPM).
            HitRule::Mean => (mean / config.quantum_ppm).floor().min(usize::MAX as f64) as usize,
        };
        Sniff::Hits(raw.min(hit_values.saturating_sub(1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gas(raw: f64, raw_units: u8) -> GasSensor {
        GasSensor {
            raw,
            raw_units,
            calib_a: 1.0,
            calib_b: 1.0,
            ..Default::default()
        }
    }

    #[test]
    fn units_convert_as_mapirlab_does() {
        let c = HitConfig::default();
        assert_eq!(gas_sensor_ppm(&gas(2.5, units::PPM), &c), Ok(2.5));
        assert_eq!(gas_sensor_ppm(&gas(2500.0, units::PPB), &c), Ok(2.5));
        let mut mox = gas(100_000.0, units::OHM);
        mox.calib_a = 0.5;
        mox.calib_b = 2.0;
        // (100000 / 50000 / 0.5)^(1/2) = 2
        assert!((gas_sensor_ppm(&mox, &c).unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(
            gas_sensor_ppm(&gas(1.0, units::VOLT), &c),
            Err(Rejection::Units)
        );
        assert_eq!(gas_sensor_ppm(&gas(1.0, 0), &c), Err(Rejection::Units));
    }

    #[test]
    fn bad_readings_are_rejected_with_their_reason() {
        let c = HitConfig::default();
        let ppm = |raw| gas_sensor_ppm(&gas(raw, units::PPM), &c);
        assert_eq!(ppm(f64::NAN), Err(Rejection::NonFinite));
        assert_eq!(ppm(f64::INFINITY), Err(Rejection::NonFinite));
        assert_eq!(ppm(-0.1), Err(Rejection::Negative));
        assert_eq!(ppm(-0.01), Ok(0.0), "within the clean-air tolerance");
        let mut mox = gas(100.0, units::OHM);
        mox.calib_a = 0.0;
        assert_eq!(gas_sensor_ppm(&mox, &c), Err(Rejection::Calibration));
        assert_eq!(
            gas_sensor_ppm(&gas(-5.0, units::OHM), &c),
            Err(Rejection::Calibration)
        );
        assert_eq!(float_ppm(f32::NAN, &c), Err(Rejection::NonFinite));
        assert_eq!(float_ppm(-1.0, &c), Err(Rejection::Negative));
    }

    #[test]
    fn stamps_must_not_go_backwards_and_frames_must_match() {
        let mut guard = StampGuard::default();
        let h = |sec, frame: &str| Header {
            stamp: Time { sec, nanosec: 0 },
            frame_id: frame.into(),
        };
        let mut take = |header: Header, frame: &str| {
            let r = guard.check(&header, frame);
            if r.is_ok() {
                guard.accept(&header);
            }
            r
        };
        assert_eq!(take(h(5, "pid"), "pid"), Ok(()));
        assert_eq!(take(h(5, "pid"), "pid"), Ok(()));
        assert_eq!(take(h(4, "pid"), "pid"), Err(Rejection::StampBackwards));
        assert_eq!(take(h(6, "mox"), "pid"), Err(Rejection::WrongFrame));
        assert_eq!(take(h(0, "pid"), "pid"), Ok(()), "unstamped");
        assert_eq!(take(h(6, "any"), ""), Ok(()), "no frame configured");
        // Checked but not accepted (say, a NaN reading): its stamp does not count.
        let mut guard = StampGuard::default();
        assert_eq!(guard.check(&h(100, "pid"), "pid"), Ok(()));
        assert_eq!(guard.check(&h(7, "pid"), "pid"), Ok(()));
    }

    #[test]
    fn windows_count_hits_clip_them_and_detect_the_source() {
        let config = HitConfig::default();
        let mut w = Window::default();
        for (i, c) in [0.0, 0.5, 0.05, 1.0, 0.2].into_iter().enumerate() {
            w.push(i as u64, c);
        }
        assert_eq!(w.opened_ns, Some(0));
        assert_eq!(w.sniff(&config, 8), Sniff::Hits(3));
        assert_eq!(w.sniff(&config, 3), Sniff::Hits(2), "clipped to H-1");
        let mean = HitConfig {
            rule: HitRule::Mean,
            quantum_ppm: 0.1,
            ..config.clone()
        };
        // mean 0.35 ppm -> 3 quanta
        assert_eq!(w.sniff(&mean, 8), Sniff::Hits(3));
        // One reading at the source's level among five is a spike: hits, not the source.
        w.push(9, 1000.0);
        assert_eq!(w.sniff(&config, 3), Sniff::Hits(2));
        assert_eq!(w.readings_needed(&config), 1);
        // Half of the readings and at least three of them: the source (6 of 11 here).
        for t in 10..15 {
            w.push(t, 1000.0);
        }
        assert_eq!(w.sniff(&config, 3), Sniff::Found);
    }

    #[test]
    fn a_window_that_looks_like_the_source_stays_open_until_it_confirms_or_not() {
        let config = HitConfig::default();
        // Readings that say "source" but too few at its level: never closed as hits early.
        for pattern in [&[1000.0, 1000.0, 0.0][..], &[1000.0, 0.0, 1000.0, 0.0]] {
            let mut w = Window::default();
            for (t, &ppm) in pattern.iter().enumerate() {
                w.push(t as u64, ppm);
            }
            assert!(w.readings_needed(&config) > w.len(), "{pattern:?}");
            // The next reading at the source's level confirms it.
            w.push(99, 1000.0);
            assert!(w.readings_needed(&config) <= w.len(), "{pattern:?}");
            assert_eq!(w.sniff(&config, 3), Sniff::Found, "{pattern:?}");
        }
        // Clean readings outweigh a spike, and the window closes as hits.
        let mut w = Window::default();
        for (t, ppm) in [1000.0, 0.0, 0.0].into_iter().enumerate() {
            w.push(t as u64, ppm);
        }
        assert_eq!(w.readings_needed(&config), 1);
        assert_eq!(w.sniff(&config, 3), Sniff::Hits(1));
    }

    #[test]
    fn one_reading_is_never_the_source_and_implausible_ones_are_rejected() {
        let config = HitConfig::default();
        let mut w = Window::default();
        w.push(0, 1000.0);
        assert_eq!(w.sniff(&config, 3), Sniff::Hits(1));
        assert_eq!(
            w.readings_needed(&config),
            FOUND_READINGS,
            "kept open to confirm"
        );
        w.push(1, 1000.0);
        assert_eq!(w.readings_needed(&config), FOUND_READINGS);
        w.push(2, 1000.0);
        assert_eq!(w.sniff(&config, 3), Sniff::Found);
        assert_eq!(float_ppm(1e30, &config), Err(Rejection::Implausible));
        assert_eq!(float_ppm(f32::MAX, &config), Err(Rejection::Implausible));
        assert_eq!(
            gas_sensor_ppm(&gas(2e6, units::PPM), &config),
            Err(Rejection::Implausible)
        );
        assert_eq!(gas_sensor_ppm(&gas(1e6, units::PPM), &config), Ok(1e6));
        let mut counters = Counters::default();
        counters.reject(Rejection::Implausible);
        assert_eq!((counters.implausible, counters.rejected_readings()), (1, 1));
    }

    #[test]
    fn configs_are_checked() {
        assert!(HitConfig::default().validate().is_ok());
        let bad = HitConfig {
            window_s: f64::NAN,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
        let bad = HitConfig {
            found_ppm: 0.01,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
        let bad = HitConfig {
            found_ppm: 2e6,
            ..Default::default()
        };
        assert!(bad.validate().is_err(), "above any concentration");
    }
}
