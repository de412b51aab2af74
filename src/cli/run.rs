//! `medsurf run`, `medsurf validate` and `medsurf stages`: the YAML pipelines.

use super::ExitError;
use anyhow::Result;
use medsurf::pipeline::{Pipeline, PipelineError, RunOverrides, stage_catalog};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Pipeline file (YAML).
    pub pipeline: PathBuf,
    /// Input volume (NIfTI, MetaImage, NRRD, or a folder of DICOM files); overrides the file's
    /// `input`.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// DICOM: the SeriesInstanceUID to read when the input folder holds several series (sets
    /// `series` of every load stage).
    #[arg(long, value_name = "UID")]
    pub series: Option<String>,
    /// Output surface (.ply); overrides the file's `output`.
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// Run report (JSON); default `<output stem>.report.json` next to the output.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Override a stage parameter: STAGE.PARAM=VALUE, where STAGE is a stage's name
    /// (e.g. `threshold.lower=0.5`, `noise.delta=10`). Repeatable.
    #[arg(long = "set", value_name = "STAGE.PARAM=VALUE")]
    pub sets: Vec<String>,
    /// Worker threads (default: all cores). Results are identical for any number.
    #[arg(long, short = 'j')]
    pub threads: Option<usize>,
}

#[derive(clap::Args, Debug)]
pub struct ValidateArgs {
    /// Pipeline file (YAML).
    pub pipeline: PathBuf,
    /// As for `run`: checked too.
    #[arg(long = "set", value_name = "STAGE.PARAM=VALUE")]
    pub sets: Vec<String>,
}

#[derive(clap::Args, Debug)]
pub struct StagesArgs {
    /// Print as Markdown tables (for docs).
    #[arg(long)]
    pub markdown: bool,
}

fn invalid(e: PipelineError) -> anyhow::Error {
    ExitError {
        code: 2,
        message: e.to_string(),
    }
    .into()
}

pub fn run(args: RunArgs) -> Result<()> {
    let ov = RunOverrides {
        input: args.input,
        output: args.output,
        report: args.report,
        sets: args.sets,
        series: args.series,
    };
    let pipeline = Pipeline::load(&args.pipeline, &ov).map_err(invalid)?;
    let pool = super::thread_pool(args.threads)?;
    let (report, result) = pool.install(|| pipeline.run_and_report());
    match result {
        Ok(()) => {
            eprintln!(
                "medsurf: wrote {} ({} s); report {}",
                report.output.as_deref().unwrap_or("(no surface)"),
                format_args!("{:.1}", report.total_seconds),
                pipeline.report.display()
            );
            Ok(())
        }
        Err(e) => Err(ExitError {
            code: e.exit_code(),
            message: format!("{e} (report: {})", pipeline.report.display()),
        }
        .into()),
    }
}

pub fn validate(args: ValidateArgs) -> Result<()> {
    let ov = RunOverrides {
        sets: args.sets,
        ..Default::default()
    };
    let p = Pipeline::load(&args.pipeline, &ov).map_err(invalid)?;
    println!(
        "{}: ok: pipeline `{}`, {} stages ({}); input {}, output {}",
        args.pipeline.display(),
        p.spec.name,
        p.spec.stages.len(),
        p.spec
            .stages
            .iter()
            .map(|s| s.name())
            .collect::<Vec<_>>()
            .join(" -> "),
        p.input.display(),
        p.output.display()
    );
    Ok(())
}

pub fn stages(args: StagesArgs) -> Result<()> {
    for (kind, doc, params) in stage_catalog() {
        if args.markdown {
            println!("### `{kind}`\n\n{doc}\n");
            println!("| key | type | default | meaning |\n|---|---|---|---|");
            for p in params {
                // A `|` inside a cell would end it: escape it.
                let cell = |t: &str| t.replace('|', "\\|");
                println!(
                    "| `{}` | {} | `{}` | {} |",
                    p.name,
                    cell(&p.kind),
                    cell(&p.default),
                    cell(&p.doc)
                );
            }
            println!();
        } else {
            println!("{kind}: {doc}");
            for p in params {
                println!(
                    "  {:<28} {:<24} default {:<12} {}",
                    p.name, p.kind, p.default, p.doc
                );
            }
            println!();
        }
    }
    Ok(())
}
