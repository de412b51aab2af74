# Settings of workflow/Snakefile; override any with `--config KEY=VALUE` (or `--configfile F`).
# Paths are relative to the directory snakemake runs in (the repository, in these defaults).
table: workflow/example.tsv       # subjects: tab-separated, `subject`, `input`, STAGE.PARAM columns
pipeline: pipelines/cohort.yaml   # the recipe run for every subject
outdir: out/cohort                # SUBJECT.ply, SUBJECT.report.json, summary.tsv
# medsurf: target/release/medsurf  # the binary (default: `medsurf` on PATH)
# threads: 2                       # threads per subject (default 2; never more than --cores)
