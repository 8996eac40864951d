#!/usr/bin/env bash
# Run an `avs bench` study on a Slurm cluster: one job array with a shard per task, and a
# merge job that starts when every task has ended well (afterok).
#
#   scripts/slurm/submit-study.sh --out DIR --shards N [--partition P] [--time T]
#                                 [--cpus C] [--avs PATH] -- BENCH_ARGS...
#
#   BENCH_ARGS   the study, as for `avs bench` (--trials, --measure, --controllers,
#                --seed, --duration); not --shard, --out or --resume, which are set here
#   --out DIR    a folder every node can write (shared file system): DIR/shard-I/ per
#                task, DIR/report/ the merged report, DIR/logs/, DIR/slurm/ the job scripts
#   --shards N   array size: task I runs `--shard I/N` (SLURM_ARRAY_TASK_ID,
#                SLURM_ARRAY_TASK_COUNT)
#   --partition  the partition (default: the cluster's default)
#   --time T     time limit per task (default 02:00:00)
#   --cpus C     CPUs per task (default 2; the task's threads follow it)
#   --avs PATH   the binary every node runs (default: this checkout's target/release/avs)
#
# Every task runs with --resume and --requeue: a task that is pre-empted, requeued or
# lost with its node goes on from its journal (DIR/shard-I/trials.jsonl) and loses only the
# trials in flight. A task that reaches its time limit is not requeued by Slurm: submit
# DIR/slurm/shard.sh again (`sbatch DIR/slurm/shard.sh`), and its shards resume; then
# `sbatch DIR/slurm/merge.sh`. Prints the array's and the merge's job ids.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out="" shards="" partition="" time_limit="02:00:00" cpus=2 avs="$here/../../target/release/avs"
while (($#)); do
  case "$1" in
    --out) out=$2; shift 2 ;;
    --shards) shards=$2; shift 2 ;;
    --partition) partition=$2; shift 2 ;;
    --time) time_limit=$2; shift 2 ;;
    --cpus) cpus=$2; shift 2 ;;
    --avs) avs=$2; shift 2 ;;
    --) shift; break ;;
    *) echo "submit-study: unknown option $1 (the study's own options go after --)" >&2; exit 2 ;;
  esac
done
[ -n "$out" ] && [ -n "$shards" ] || { echo "submit-study: --out and --shards are required" >&2; exit 2; }
[[ "$shards" =~ ^[1-9][0-9]*$ ]] || { echo "submit-study: --shards $shards: a positive integer" >&2; exit 2; }
for a in "$@"; do
  case "$a" in --shard|--shard=*|--out|--out=*|--resume) echo "submit-study: $a is set by the script" >&2; exit 2 ;; esac
done
[ -x "$avs" ] || { echo "submit-study: $avs is not an executable (cargo build --release first, or --avs)" >&2; exit 2; }
avs=$(realpath "$avs")
out=$(realpath -m "$out")
mkdir -p "$out/logs" "$out/slurm"
study=$(printf ' %q' "$@")
part_line=""
[ -n "$partition" ] && part_line="#SBATCH --partition=$partition"

cat >"$out/slurm/shard.sh" <<JOB
#!/usr/bin/env bash
#SBATCH --job-name=avs-study
#SBATCH --array=1-$shards
#SBATCH --cpus-per-task=$cpus
#SBATCH --time=$time_limit
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=$out/logs/shard-%a.log
$part_line
# One shard of the study per array task; --resume goes on from the shard's journal.
set -euo pipefail
export RAYON_NUM_THREADS=\${SLURM_CPUS_PER_TASK:-$cpus}
task=\${SLURM_ARRAY_TASK_ID:?not an array task}
count=\${SLURM_ARRAY_TASK_COUNT:-$shards}
echo "avs-study: task \$task of \$count on \$(hostname -s), restart \${SLURM_RESTART_COUNT:-0}"
exec $(printf '%q' "$avs") bench$study --shard "\$task/\$count" --out "$out/shard-\$task" --resume
JOB

{
  echo "#!/usr/bin/env bash"
  echo "#SBATCH --job-name=avs-study-merge"
  echo "#SBATCH --cpus-per-task=1"
  echo "#SBATCH --time=00:30:00"
  echo "#SBATCH --output=$out/logs/merge.log"
  [ -n "$part_line" ] && echo "$part_line"
  echo "# The shards' trials merged into the study's report (refuses missing or duplicate trials)."
  echo "set -euo pipefail"
  printf 'exec %q bench merge' "$avs"
  for i in $(seq 1 "$shards"); do printf ' %q' "$out/shard-$i"; done
  printf ' --out %q\n' "$out/report"
} >"$out/slurm/merge.sh"

array=$(sbatch --parsable "$out/slurm/shard.sh")
array=${array%%;*}
merge=$(sbatch --parsable --dependency="afterok:$array" "$out/slurm/merge.sh")
merge=${merge%%;*}
echo "array job $array ($shards shards), merge job $merge (after the array ends well); logs in $out/logs/"
