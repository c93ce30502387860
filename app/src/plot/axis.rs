//! Axis ranges and "nice" 1-2-5 tick positions and labels.

/// Ticks an axis aims for; the 1-2-5 rounding gives between about half and twice as many.
pub(super) const TARGET_TICKS: usize = 6;

/// Most ticks an axis ever draws (a guard against pathological ranges).
const MAX_TICKS: usize = 60;

/// Running minimum and maximum of the finite values seen; NaN and ±∞ are ignored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Bounds {
    pub min: f64,
    pub max: f64,
}

impl Default for Bounds {
    fn default() -> Self {
        Self {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }
    }
}

impl Bounds {
    pub fn include(&mut self, value: f64) {
        if value.is_finite() {
            self.min = self.min.min(value);
            self.max = self.max.max(value);
        }
    }

    pub fn is_empty(&self) -> bool {
        self.min > self.max
    }

    /// A range of positive width: (0, 1) when nothing was seen, and a constant widened by 10 %
    /// of its magnitude (or ±1 around 0) so that it sits in the middle of the axis.
    pub fn widened(&self) -> (f64, f64) {
        if self.is_empty() {
            return (0.0, 1.0);
        }
        let (min, max) = (self.min, self.max);
        let span = max - min;
        if span.is_finite() && span > 1e-12 * min.abs().max(max.abs()) && span > 0.0 {
            return (min, max);
        }
        let centre = 0.5 * (min + max);
        let pad = if centre == 0.0 {
            1.0
        } else {
            0.1 * centre.abs()
        };
        (centre - pad, centre + pad)
    }
}

/// How data values are spaced along an axis.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Scale {
    /// Equal steps for equal differences (the default).
    #[default]
    Linear,
    /// Symmetric logarithmic: linear within ±`threshold`, logarithmic beyond it, so that values
    /// spanning several decades (a reward that climbs from −100,000 to −100) stay readable at
    /// both ends. Ticks at 0 and ±threshold × 10ᵏ. A non-positive or non-finite threshold
    /// falls back to linear.
    SymLog {
        /// Where the linear part ends (> 0).
        threshold: f64,
    },
}

impl Scale {
    /// The position of `value` on the scale, up to an affine map.
    fn transform(self, value: f64) -> f64 {
        match self {
            Self::Linear => value,
            Self::SymLog { threshold } => value.signum() * (value.abs() / threshold).ln_1p(),
        }
    }
}

/// One axis: the drawn range and its tick positions.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Axis {
    pub min: f64,
    pub max: f64,
    pub ticks: Vec<f64>,
    step: f64,
    scale: Scale,
}

impl Axis {
    /// The data range widened outwards to the nearest ticks.
    pub fn auto(bounds: Bounds) -> Self {
        let (min, max) = bounds.widened();
        let step = nice_step((max - min) / TARGET_TICKS as f64);
        if !step.is_finite() || step <= 0.0 {
            return Self::exact(min, max);
        }
        let (nice_min, nice_max) = ((min / step).floor() * step, (max / step).ceil() * step);
        if !(nice_min.is_finite() && nice_max.is_finite()) {
            return Self::exact(min, max);
        }
        Self::exact(nice_min, nice_max)
    }

    /// Exactly `[min, max]` (swapped if reversed, widened if empty) with nice ticks inside it.
    pub fn exact(min: f64, max: f64) -> Self {
        let mut bounds = Bounds::default();
        bounds.include(min);
        bounds.include(max);
        let (min, max) = bounds.widened();
        let step = nice_step((max - min) / TARGET_TICKS as f64);
        let ticks = ticks_within(min, max, step);
        Self {
            min,
            max,
            ticks,
            step,
            scale: Scale::Linear,
        }
    }

    /// An axis of `scale` over `bounds` (or exactly `range`): linear as [`Axis::auto`] /
    /// [`Axis::exact`]; symlog widened outwards to 0 or the next ±threshold × 10ᵏ.
    pub fn with_scale(bounds: Bounds, range: Option<(f64, f64)>, scale: Scale) -> Self {
        let threshold = match scale {
            Scale::SymLog { threshold } if threshold.is_finite() && threshold > 0.0 => threshold,
            _ => return range.map_or_else(|| Self::auto(bounds), |(a, b)| Self::exact(a, b)),
        };
        let (min, max) = match range {
            Some((a, b)) => {
                let mut exact = Bounds::default();
                exact.include(a);
                exact.include(b);
                exact.widened()
            }
            None => {
                let (min, max) = bounds.widened();
                (
                    symlog_outwards(min, threshold, false),
                    symlog_outwards(max, threshold, true),
                )
            }
        };
        let mut ticks: Vec<f64> = (0..MAX_TICKS as i32 / 2)
            .map(|k| threshold * 10f64.powi(k))
            .take_while(|t| t.is_finite() && *t <= min.abs().max(max.abs()) * (1.0 + 1e-9))
            .flat_map(|t| [-t, t])
            .chain([0.0])
            .filter(|t| (min - 1e-9 * min.abs()..=max + 1e-9 * max.abs()).contains(t))
            .collect();
        ticks.sort_by(f64::total_cmp);
        Self {
            min,
            max,
            ticks,
            step: f64::NAN,
            scale: Scale::SymLog { threshold },
        }
    }

    /// Fraction of the way from `min` to `max` (0 at `min`, 1 at `max`).
    pub fn fraction(&self, value: f64) -> f64 {
        let t = |v: f64| self.scale.transform(v);
        (t(value) - t(self.min)) / (t(self.max) - t(self.min))
    }

    /// Label text for a tick of this axis.
    pub fn label(&self, value: f64) -> String {
        format_tick(value, self.step)
    }
}

/// `value` moved away from the middle of the axis (down for the lower end, up for the upper)
/// to 0 or the next ±threshold × 10ᵏ.
fn symlog_outwards(value: f64, threshold: f64, upper: bool) -> f64 {
    let magnitude = value.abs();
    // Moving away from zero (the lower end of a negative value, the upper of a positive one)
    // rounds the magnitude up to a decade; moving towards zero rounds it down.
    let away = (value < 0.0) != upper;
    if magnitude <= threshold {
        return if away { threshold.copysign(value) } else { 0.0 };
    }
    let decades = (magnitude / threshold).log10();
    let k = if away {
        (decades - 1e-9).ceil()
    } else {
        (decades + 1e-9).floor()
    };
    (threshold * 10f64.powf(k)).copysign(value)
}

/// The 1, 2 or 5 × 10ᵏ step at or above `raw`.
pub(super) fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return f64::NAN;
    }
    let magnitude = 10f64.powf(raw.log10().floor());
    let fraction = raw / magnitude;
    let nice = if fraction <= 1.0 + 1e-9 {
        1.0
    } else if fraction <= 2.0 + 1e-9 {
        2.0
    } else if fraction <= 5.0 + 1e-9 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

/// Multiples of `step` in `[min, max]` (with a little tolerance for rounding); the two ends
/// when `step` is unusable.
fn ticks_within(min: f64, max: f64, step: f64) -> Vec<f64> {
    if !(step.is_finite() && step > 0.0) || (max - min) / step > MAX_TICKS as f64 {
        return vec![min, max];
    }
    let tolerance = 1e-9 * step;
    let first = (min / step - 1e-9).ceil() as i64;
    (0..=MAX_TICKS as i64)
        .map(|i| (first + i) as f64 * step)
        .take_while(|&t| t <= max + tolerance)
        .map(|t| if t.abs() < tolerance { 0.0 } else { t })
        .collect()
}

/// A tick label with just enough decimals for the step, or scientific notation for very large
/// or very small values.
pub(super) fn format_tick(value: f64, step: f64) -> String {
    if value == 0.0 || !value.is_finite() {
        return if value.is_finite() {
            "0".into()
        } else {
            String::new()
        };
    }
    let step = if step.is_finite() && step > 0.0 {
        step
    } else {
        value.abs()
    };
    let magnitude = value.abs();
    if magnitude >= 1e5 || step < 1e-4 {
        let digits = (magnitude.log10().floor() - step.log10().floor()).clamp(0.0, 6.0) as usize;
        return format!("{value:.digits$e}");
    }
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{value:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_are_one_two_five() {
        assert_eq!(nice_step(0.13), 0.2);
        assert_eq!(nice_step(3.0), 5.0);
        assert_eq!(nice_step(7.0), 10.0);
        assert_eq!(nice_step(1.0), 1.0);
        assert!((nice_step(0.0004) - 0.0005).abs() < 1e-15);
        assert!(nice_step(0.0).is_nan());
    }

    #[test]
    fn auto_axis_covers_the_data_with_round_ticks() {
        let mut b = Bounds::default();
        for v in [-3.2, 11.7, f64::NAN] {
            b.include(v);
        }
        let axis = Axis::auto(b);
        assert_eq!((axis.min, axis.max), (-5.0, 15.0));
        assert_eq!(axis.ticks, [-5.0, 0.0, 5.0, 10.0, 15.0]);
        assert_eq!(axis.label(5.0), "5");
    }

    #[test]
    fn empty_constant_and_reversed_ranges() {
        let axis = Axis::auto(Bounds::default());
        assert_eq!((axis.min, axis.max), (0.0, 1.0));
        let mut constant = Bounds::default();
        constant.include(-50.0);
        let axis = Axis::auto(constant);
        assert!(axis.min < -50.0 && axis.max > -50.0);
        let axis = Axis::exact(3.0, 1.0);
        assert_eq!((axis.min, axis.max), (1.0, 3.0));
        let huge = Axis::exact(-f64::MAX, f64::MAX);
        assert!(!huge.ticks.is_empty() && huge.ticks.len() <= MAX_TICKS + 1);
    }

    #[test]
    fn symlog_spreads_decades_evenly_and_ticks_them() {
        let mut b = Bounds::default();
        for v in [-95_000.0, -420.0, -150.0] {
            b.include(v);
        }
        let axis = Axis::with_scale(b, None, Scale::SymLog { threshold: 100.0 });
        assert_eq!((axis.min, axis.max), (-100_000.0, -100.0));
        assert_eq!(axis.ticks, [-100_000.0, -10_000.0, -1000.0, -100.0]);
        // Each decade takes the same share of the axis (up to the ln(1 + x) near the threshold).
        let share = |a: f64, b: f64| axis.fraction(b) - axis.fraction(a);
        let (upper, lower) = (share(-1000.0, -100.0), share(-100_000.0, -10_000.0));
        assert!((upper / lower - 1.0).abs() < 0.3, "{upper} vs {lower}");
        assert!(
            axis.fraction(-420.0) > 0.7,
            "the end of a learning curve is readable"
        );
        assert_eq!(axis.label(-10_000.0), "-10000");
        // Across zero, with the linear part in the middle.
        let mut b = Bounds::default();
        b.include(-5000.0);
        b.include(30.0);
        let axis = Axis::with_scale(b, None, Scale::SymLog { threshold: 100.0 });
        assert_eq!((axis.min, axis.max), (-10_000.0, 100.0));
        assert!(axis.ticks.contains(&0.0) && axis.ticks.contains(&-1000.0));
        assert!(
            (axis.fraction(axis.min)).abs() < 1e-12
                && (axis.fraction(axis.max) - 1.0).abs() < 1e-12
        );
        // Unusable thresholds are linear.
        let linear = Axis::with_scale(b, None, Scale::SymLog { threshold: 0.0 });
        assert_eq!(linear, Axis::auto(b));
    }

    #[test]
    fn labels_have_the_decimals_of_the_step() {
        assert_eq!(format_tick(0.30000000000000004, 0.1), "0.3");
        assert_eq!(format_tick(-0.05, 0.05), "-0.05");
        assert_eq!(format_tick(250000.0, 50000.0), "2.5e5");
        assert_eq!(format_tick(-20000.0, 5000.0), "-20000");
        assert_eq!(format_tick(0.0, 1.0), "0");
    }
}
