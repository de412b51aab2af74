//! Panel layout and decorations: where the mesh goes in a panel, labels, the colour bar, and
//! the assembly of panels into a sheet (one column per mesh, one row per mode).

use super::colormap;
use super::font;

/// Dark grey of text and frames.
pub(crate) const INK: [u8; 3] = [40, 40, 40];
/// Light grey of the lines between panels.
pub(crate) const SEPARATOR: [u8; 3] = [200, 200, 200];

/// The layout of every panel of one render (the same for all panels, so that all panels
/// share one camera).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Layout {
    pub width: u32,
    pub height: u32,
    /// Font scale of labels and ticks.
    pub text_scale: u32,
    /// Height of the label strip at the top (0 without labels).
    pub label_h: u32,
    /// Width of the colour-bar strip at the right (0 without a colour bar).
    pub bar_w: u32,
}

impl Layout {
    /// Layout of a `width x height` panel, with a label strip if `labels`, and room for a
    /// colour bar whose tick labels are `ticks` if given.
    pub fn new(width: u32, height: u32, labels: bool, ticks: Option<&[String; 3]>) -> Layout {
        let text_scale = ((width.min(height) + 30) / 160).max(1);
        let pad = 3 * text_scale;
        let label_h = if labels {
            font::GLYPH_HEIGHT * text_scale + 2 * pad
        } else {
            0
        };
        let bar_w = match ticks {
            Some(t) => {
                let tw = t
                    .iter()
                    .map(|s| font::text_width(s, text_scale))
                    .max()
                    .unwrap_or(0);
                pad + 4 * text_scale + pad + tw + pad
            }
            None => 0,
        };
        // Never let decorations take more than half the panel.
        let label_h = label_h.min(height / 2);
        let bar_w = bar_w.min(width / 2);
        Layout {
            width,
            height,
            text_scale,
            label_h,
            bar_w,
        }
    }

    /// The viewport of the mesh, `(x, y, w, h)` in panel pixels.
    pub fn viewport(&self) -> (f64, f64, f64, f64) {
        (
            0.0,
            self.label_h as f64,
            (self.width - self.bar_w) as f64,
            (self.height - self.label_h) as f64,
        )
    }
}

/// Draws the label text into the top strip of a panel buffer.
pub(crate) fn draw_label(buf: &mut [u8], layout: &Layout, text: &str) {
    if layout.label_h == 0 || text.is_empty() {
        return;
    }
    let s = layout.text_scale;
    let pad = 3 * s;
    font::draw_text(
        buf,
        layout.width,
        layout.height,
        pad as i64,
        pad as i64,
        text,
        s,
        INK,
    );
}

/// Tick labels (top, middle, bottom) of the colour bar of `range`.
pub(crate) fn ticks(range: (f64, f64)) -> [String; 3] {
    let (lo, hi) = range;
    [
        colormap::format_tick(hi),
        colormap::format_tick(0.5 * (lo + hi)),
        colormap::format_tick(lo),
    ]
}

/// Draws the vertical colour bar of `range` (red `hi` at the top, blue `lo` at the bottom)
/// with three tick labels into the right strip of a panel buffer.
pub(crate) fn draw_colour_bar(buf: &mut [u8], layout: &Layout, range: (f64, f64)) {
    if layout.bar_w == 0 {
        return;
    }
    let (w, h) = (layout.width as i64, layout.height as i64);
    let s = layout.text_scale as i64;
    let pad = 3 * s;
    let x0 = w - layout.bar_w as i64 + pad;
    let bw = 4 * s;
    let top = layout.label_h as i64 + (h - layout.label_h as i64) / 5;
    let bottom = h - (h - layout.label_h as i64) / 5;
    if bottom - top < 3 {
        return;
    }
    let mut put = |x: i64, y: i64, c: [u8; 3]| {
        if x >= 0 && y >= 0 && x < w && y < h {
            let i = ((y * w + x) * 3) as usize;
            buf[i..i + 3].copy_from_slice(&c);
        }
    };
    for y in top..=bottom {
        let t = (bottom - y) as f64 / (bottom - top) as f64;
        let c = colormap::diverging(t);
        for x in x0..x0 + bw {
            put(x, y, c);
        }
        put(x0 - 1, y, INK);
        put(x0 + bw, y, INK);
    }
    for x in x0 - 1..=x0 + bw {
        put(x, top - 1, INK);
        put(x, bottom + 1, INK);
    }
    let t = ticks(range);
    let gh = font::GLYPH_HEIGHT as i64 * s;
    let tx = x0 + bw + pad;
    let mid = (top + bottom) / 2;
    for y in [top, mid, bottom] {
        put(x0 + bw + 1, y, INK);
    }
    for (text, y) in t.iter().zip([top, mid, bottom]) {
        font::draw_text(
            buf,
            layout.width,
            layout.height,
            tx,
            y - gh / 2,
            text,
            s as u32,
            INK,
        );
    }
}

/// Copies panel `(col, row)` of `pw x ph` pixels into the sheet of `cols` panels per row,
/// with a one-pixel separator on its right and bottom edges when a neighbour follows.
#[allow(clippy::too_many_arguments)]
pub(crate) fn blit(
    sheet: &mut [u8],
    cols: u32,
    rows: u32,
    panel: &[u8],
    pw: u32,
    ph: u32,
    col: u32,
    row: u32,
) {
    let sw = (cols * pw) as usize;
    for y in 0..ph as usize {
        let dst = ((row as usize * ph as usize + y) * sw + col as usize * pw as usize) * 3;
        let src = y * pw as usize * 3;
        sheet[dst..dst + pw as usize * 3].copy_from_slice(&panel[src..src + pw as usize * 3]);
        if col + 1 < cols {
            let i = dst + (pw as usize - 1) * 3;
            sheet[i..i + 3].copy_from_slice(&SEPARATOR);
        }
    }
    if row + 1 < rows {
        let y = row as usize * ph as usize + ph as usize - 1;
        let dst = (y * sw + col as usize * pw as usize) * 3;
        for x in 0..pw as usize {
            sheet[dst + x * 3..dst + x * 3 + 3].copy_from_slice(&SEPARATOR);
        }
    }
}
