//! `medsurf batch`: one pipeline over a table of subjects, several at a time, resumable.

use super::ExitError;
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use medsurf::pipeline::RunError;
use medsurf::pipeline::batch::{
    BatchError, Freshness, Job, Plan, SummaryRow, read_report, summary_row, write_summary,
};
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Table of subjects: tab-separated, a header row naming `subject`, `input` and any
    /// `STAGE.PARAM` override columns (an empty cell keeps the pipeline's value); inputs are
    /// relative to the table's folder.
    pub table: PathBuf,
    /// Pipeline file (YAML) run for every subject.
    #[arg(long)]
    pub pipeline: PathBuf,
    /// Output folder: SUBJECT.ply, SUBJECT.report.json and summary.tsv.
    #[arg(long)]
    pub outdir: PathBuf,
    /// Subjects run at the same time; the threads are shared among them.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Worker threads in all (default: all cores). Results are identical for any number.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Run every subject, also those whose outputs are up to date.
    #[arg(long)]
    pub force: bool,
    /// Check the table and print each subject's job as one JSON line; run nothing (the
    /// Snakemake workflow reads this).
    #[arg(long, conflicts_with_all = ["summary_only", "force"])]
    pub plan: bool,
    /// Write OUTDIR/summary.tsv from the reports already in OUTDIR; run nothing.
    #[arg(long, conflicts_with = "force")]
    pub summary_only: bool,
}

fn invalid(e: BatchError) -> anyhow::Error {
    ExitError {
        code: 2,
        message: e.to_string(),
    }
    .into()
}

/// How one subject ended.
enum Outcome {
    /// Up to date: its report as it is.
    Skipped(serde_json::Value),
    /// Ran: its report, and the error if it failed.
    Ran(serde_json::Value, Option<RunError>),
    /// Could not run, or ended without a report (exit code, message).
    Broken(u64, String),
}

/// `threads` split into `workers` near-equal parts of at least one.
fn split_threads(threads: usize, workers: usize) -> Vec<usize> {
    (0..workers)
        .map(|i| (threads / workers + usize::from(i < threads % workers)).max(1))
        .collect()
}

/// Runs one subject in `pool`, as `medsurf run` would.
fn run_subject(job: &Job, pool: &rayon::ThreadPool) -> Outcome {
    // Nothing of an earlier run is removed first: a run that fails leaves the files an earlier
    // run wrote as they were (its report lists them under `untouched_outputs`), as `medsurf run`
    // does.
    let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        pool.install(|| {
            // Warnings of the stages name the subject.
            let _span = tracing::error_span!("batch", subject = %job.subject).entered();
            job.pipeline.run_and_report()
        })
    }));
    match ran {
        Ok((report, result)) => Outcome::Ran(
            serde_json::to_value(&report).unwrap_or_default(),
            result.err(),
        ),
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown".into());
            Outcome::Broken(101, format!("internal error (panic: {what})"))
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    if args.jobs == 0 {
        anyhow::bail!("--jobs must be at least 1");
    }
    if args.threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    let plan = Plan::new(&args.table, &args.pipeline, &args.outdir).map_err(invalid)?;
    if args.plan {
        for job in &plan.jobs {
            println!("{}", serde_json::to_string(&job.plan_line())?);
        }
        return Ok(());
    }
    std::fs::create_dir_all(&plan.outdir)
        .with_context(|| format!("cannot create the output folder {}", plan.outdir.display()))?;
    if args.summary_only {
        return summary_only(&plan);
    }
    let pb = medsurf::progress::bar(plan.jobs.len() as u64, "subjects");
    medsurf::progress::hide_later_bars();
    let (mut outcomes, todo) = triage(&plan, args.force, &pb);
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    for (i, o) in run_subjects(&plan, &todo, args.jobs, threads, &pb)? {
        outcomes[i] = Some(o);
    }
    pb.finish_and_clear();
    finish(&plan, outcomes)
}

/// A message above the progress bar.
fn say(pb: &ProgressBar, msg: String) {
    pb.suspend(|| eprintln!("medsurf: {msg}"));
}

/// `--summary-only`: the summary of the reports already in the output folder.
fn summary_only(plan: &Plan) -> Result<()> {
    let summary = plan.summary_path();
    let rows: Vec<SummaryRow> = plan
        .jobs
        .iter()
        .map(|j| match read_report(j.report()) {
            Some(r) => summary_row(&j.subject, &r),
            None => SummaryRow::without_report(&j.subject, "missing", None),
        })
        .collect();
    write_summary(&summary, &rows)
        .with_context(|| format!("cannot write {}", summary.display()))?;
    let missing = rows.iter().filter(|r| r.status == "missing").count();
    eprintln!(
        "medsurf: batch: summary of {} subjects ({missing} without a report) in {}",
        rows.len(),
        summary.display()
    );
    Ok(())
}

/// The subjects that are up to date (their outcome, counted on the bar) and the indices of
/// those to run (all with `force`).
fn triage(plan: &Plan, force: bool, pb: &ProgressBar) -> (Vec<Option<Outcome>>, Vec<usize>) {
    let mut outcomes: Vec<Option<Outcome>> = (0..plan.jobs.len()).map(|_| None).collect();
    let mut todo = Vec::new();
    for (i, job) in plan.jobs.iter().enumerate() {
        let fresh = if force {
            Freshness::Stale("--force".into())
        } else {
            job.freshness()
        };
        match (fresh, read_report(job.report())) {
            (Freshness::UpToDate, Some(report)) => {
                say(
                    pb,
                    format!(
                        "{}: up to date (same params_sha256, input size and mtime), skipped",
                        job.subject
                    ),
                );
                outcomes[i] = Some(Outcome::Skipped(report));
                pb.inc(1);
            }
            (Freshness::Stale(why), _) => {
                tracing::info!("{}: runs: {why}", job.subject);
                todo.push(i);
            }
            (Freshness::UpToDate, None) => todo.push(i),
        }
    }
    (outcomes, todo)
}

/// Runs the subjects `todo` (indices of `plan.jobs`), `jobs` at a time, each worker in its own
/// pool of its share of `threads`; returns the outcomes as they ended.
fn run_subjects(
    plan: &Plan,
    todo: &[usize],
    jobs: usize,
    threads: usize,
    pb: &ProgressBar,
) -> Result<Vec<(usize, Outcome)>> {
    let workers = jobs.min(todo.len()).max(1);
    let pools = split_threads(threads, workers)
        .into_iter()
        .map(|t| rayon::ThreadPoolBuilder::new().num_threads(t).build())
        .collect::<Result<Vec<_>, _>>()?;
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<(usize, Outcome)>> = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for pool in &pools {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&i) = todo.get(k) else { break };
                    let job = &plan.jobs[i];
                    let outcome = run_subject(job, pool);
                    announce(job, &outcome, pb);
                    pb.inc(1);
                    if let Ok(mut d) = done.lock() {
                        d.push((i, outcome));
                    }
                }
            });
        }
    });
    Ok(done.into_inner().unwrap_or_default())
}

/// The line that says how a subject that ran ended.
fn announce(job: &Job, outcome: &Outcome, pb: &ProgressBar) {
    match outcome {
        Outcome::Ran(r, None) => say(
            pb,
            format!(
                "{}: ok ({:.1} s)",
                job.subject,
                r["total_seconds"].as_f64().unwrap_or(0.0)
            ),
        ),
        Outcome::Ran(_, Some(e)) => say(
            pb,
            format!("{}: failed (exit {}): {e}", job.subject, e.exit_code()),
        ),
        Outcome::Broken(code, m) => say(pb, format!("{}: failed (exit {code}): {m}", job.subject)),
        Outcome::Skipped(_) => {}
    }
}

/// Writes the summary of every subject and says how the batch ended: an error (exit 1) naming
/// the subjects that failed.
fn finish(plan: &Plan, outcomes: Vec<Option<Outcome>>) -> Result<()> {
    let n = plan.jobs.len();
    let summary = plan.summary_path();
    let mut skipped = 0;
    let mut failed: Vec<String> = Vec::new();
    let rows: Vec<SummaryRow> = plan
        .jobs
        .iter()
        .zip(outcomes)
        .map(|(job, o)| {
            let row = match o {
                Some(Outcome::Skipped(r)) => {
                    skipped += 1;
                    summary_row(&job.subject, &r)
                }
                Some(Outcome::Ran(r, _)) => summary_row(&job.subject, &r),
                Some(Outcome::Broken(code, _)) => {
                    SummaryRow::without_report(&job.subject, "failed", Some(code))
                }
                None => SummaryRow::without_report(&job.subject, "failed", None),
            };
            if row.status != "ok" {
                failed.push(format!(
                    "{} (exit {})",
                    job.subject,
                    row.exit_code.map_or("?".into(), |c| c.to_string())
                ));
            }
            row
        })
        .collect();
    write_summary(&summary, &rows)
        .with_context(|| format!("cannot write {}", summary.display()))?;
    eprintln!(
        "medsurf: batch: {n} subjects: {} ok ({skipped} up to date, skipped), {} failed; summary {}",
        n - failed.len(),
        failed.len(),
        summary.display()
    );
    if failed.is_empty() {
        Ok(())
    } else {
        Err(ExitError {
            code: 1,
            message: format!(
                "{} of {n} subjects failed: {}; see {}",
                failed.len(),
                failed.join(", "),
                summary.display()
            ),
        }
        .into())
    }
}

#[cfg(test)]
mod tests {
    use super::split_threads;

    #[test]
    fn threads_are_shared() {
        assert_eq!(split_threads(8, 3), [3, 3, 2]);
        assert_eq!(split_threads(2, 4), [1, 1, 1, 1]);
        assert_eq!(split_threads(4, 1), [4]);
    }
}
