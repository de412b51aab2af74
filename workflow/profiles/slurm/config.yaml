# Snakemake profile: every subject is one Slurm job (snakemake-executor-plugin-slurm, PyPI).
#   snakemake --snakefile workflow/Snakefile --profile workflow/profiles/slurm \
#       --config table=T.tsv pipeline=P.yaml outdir=D medsurf=/shared/bin/medsurf
# Run it on a login node, on a file system the compute nodes share. See docs/cohorts.md.
executor: slurm
jobs: 100            # subjects queued or running at once
retries: 1           # a job that failed (e.g. killed for memory) runs again with twice mem_mb and runtime
latency-wait: 60     # seconds to wait for outputs to appear on a shared file system
printshellcmds: true
set-threads:
  medsurf_run: 4     # threads per subject (cpus-per-task)
default-resources:
  # Most clusters need an account and a partition: `sacctmgr show assoc user=$USER` lists your
  # accounts, `sinfo -s` the partitions. Uncomment and fill in:
  # slurm_account: "my_account"
  # slurm_partition: "my_partition"
  mem_mb: 1000       # a fallback: medsurf_run sizes its own from the volume's voxels
  runtime: 30        # minutes, likewise
