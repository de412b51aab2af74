//! Progress bars for long work: drawn on stderr with indicatif, only when stderr is a
//! terminal (never in logs, pipes or CI).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};

static HIDDEN: AtomicBool = AtomicBool::new(false);

/// Hides every bar made from now on by [`bar`], process-wide. `medsurf batch` calls it after
/// making its own bar of subjects, over which the stages of several subjects at once would draw.
pub fn hide_later_bars() {
    HIDDEN.store(true, Ordering::Relaxed);
}

/// A progress bar of `len` steps labelled `message`; hidden when stderr is not a terminal (or
/// after [`hide_later_bars`]).
pub fn bar(len: u64, message: &str) -> ProgressBar {
    let pb = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::hidden());
    if std::io::stderr().is_terminal() && !HIDDEN.load(Ordering::Relaxed) {
        pb.set_draw_target(ProgressDrawTarget::stderr());
        if let Ok(style) = ProgressStyle::with_template(
            "{msg:>14} [{elapsed_precise}] {wide_bar} {pos}/{len} ({eta})",
        ) {
            pb.set_style(style);
        }
    }
    pb.set_message(message.to_string());
    pb
}
