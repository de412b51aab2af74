//! Colour maps: the diverging blue-white-red map of the curvature mode, the normal map, and
//! the robust range of a set of values.
//!
//! References: the 11-class "RdBu" diverging scheme of ColorBrewer (Harrower & Brewer,
//! "ColorBrewer.org: an online tool for selecting colour schemes for maps", The Cartographic
//! Journal 40(1), 2003), interpolated linearly in sRGB between its classes.

/// ColorBrewer RdBu (11 classes) from blue (negative) through near-white to red (positive).
const RDBU: [[f64; 3]; 11] = [
    [5.0, 48.0, 97.0],
    [33.0, 102.0, 172.0],
    [67.0, 147.0, 195.0],
    [146.0, 197.0, 222.0],
    [209.0, 229.0, 240.0],
    [247.0, 247.0, 247.0],
    [253.0, 219.0, 199.0],
    [244.0, 165.0, 130.0],
    [214.0, 96.0, 77.0],
    [178.0, 24.0, 43.0],
    [103.0, 0.0, 31.0],
];

/// Diverging colour of `t` in `[0, 1]` (clamped; NaN maps to the centre): 0 is dark blue,
/// 0.5 near-white, 1 dark red.
pub fn diverging(t: f64) -> [u8; 3] {
    let t = if t.is_nan() { 0.5 } else { t.clamp(0.0, 1.0) };
    let x = t * (RDBU.len() - 1) as f64;
    let i = (x.floor() as usize).min(RDBU.len() - 2);
    let f = x - i as f64;
    let (a, b) = (RDBU[i], RDBU[i + 1]);
    [0, 1, 2].map(|k| (a[k] + f * (b[k] - a[k])).round() as u8)
}

/// Colour of value `v` on the range `(lo, hi)`: `lo` is dark blue, the midpoint near-white,
/// `hi` dark red; values outside are clamped.
pub fn map_value(v: f64, (lo, hi): (f64, f64)) -> [u8; 3] {
    diverging((v - lo) / (hi - lo))
}

/// Normal-map colour of a unit vector: `(n + 1) / 2` per component, scaled to 0..=255.
pub fn normal_rgb(n: [f64; 3]) -> [u8; 3] {
    n.map(|c| ((c.clamp(-1.0, 1.0) + 1.0) * 0.5 * 255.0).round() as u8)
}

/// The quantile `q` in `[0, 1]` of `values` (nearest rank on the sorted values); `None` when
/// empty. Deterministic: it sorts a copy with a total order.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    let (_, x, _) = v.select_nth_unstable_by(k, f64::total_cmp);
    Some(*x)
}

/// Symmetric robust range `(-m, m)` of signed values, `m` the `q` quantile of `|v|`, so that
/// zero maps to white and outliers (a few spiky vertices) do not wash out the map. Falls back
/// to `(-1, 1)` when every value is zero.
pub fn symmetric_range(values: &[f64], q: f64) -> (f64, f64) {
    let abs: Vec<f64> = values.iter().map(|v| v.abs()).collect();
    match quantile(&abs, q) {
        Some(m) if m > 0.0 && m.is_finite() => (-m, m),
        _ => (-1.0, 1.0),
    }
}

/// A short label for a colour-bar tick: three significant digits, at most about 9 characters.
pub fn format_tick(v: f64) -> String {
    if v == 0.0 {
        return "0".to_string();
    }
    let a = v.abs();
    if (1e-3..1e4).contains(&a) {
        let digits = (2 - a.log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.2e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diverging_ends_and_centre() {
        assert_eq!(diverging(0.0), [5, 48, 97]);
        assert_eq!(diverging(0.5), [247, 247, 247]);
        assert_eq!(diverging(1.0), [103, 0, 31]);
        assert_eq!(diverging(-3.0), diverging(0.0));
        assert_eq!(diverging(f64::NAN), diverging(0.5));
        assert_eq!(map_value(2.0, (-2.0, 2.0)), [103, 0, 31]);
    }

    #[test]
    fn normal_colours() {
        assert_eq!(normal_rgb([1.0, 0.0, 0.0]), [255, 128, 128]);
        assert_eq!(normal_rgb([0.0, -1.0, 0.0]), [128, 0, 128]);
    }

    #[test]
    fn robust_range_ignores_outliers() {
        let mut v: Vec<f64> = (0..100).map(|i| (i as f64 - 50.0) / 50.0).collect();
        v.push(1e6);
        let (lo, hi) = symmetric_range(&v, 0.95);
        assert!(lo == -hi && hi > 0.8 && hi < 1.01, "{lo} {hi}");
        assert_eq!(symmetric_range(&[0.0, 0.0], 0.95), (-1.0, 1.0));
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn tick_labels() {
        assert_eq!(format_tick(0.0), "0");
        assert_eq!(format_tick(0.2531), "0.253");
        assert_eq!(format_tick(-12.34), "-12.3");
        assert_eq!(format_tick(123.4), "123");
        assert_eq!(format_tick(1.5e-5), "1.50e-5");
    }
}
