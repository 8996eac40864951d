#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, without systemd, for trying the study's
# job arrays (and for their test): munged, slurmctld and slurmd in the background, with a
# minimal configuration written into DIR (no accounting, proctrack/linuxproc, task/none,
# one partition `avs` holding this node).
#
#   scripts/slurm/local-cluster.sh start DIR   # prints `export SLURM_CONF=DIR/slurm.conf`
#   scripts/slurm/local-cluster.sh stop DIR    # stops the daemons it started, by their PIDs
#
# Needs Debian 12's slurmctld, slurmd, slurm-client and munge (scripts/setup.sh installs
# them). The daemons run as the calling user; a munged already running is used as it is.
set -euo pipefail
cmd=${1:?usage: local-cluster.sh start|stop DIR}
dir=$(realpath -m "${2:?usage: local-cluster.sh start|stop DIR}")
conf="$dir/slurm.conf"

stop() {
  for name in slurmd slurmctld munged; do
    pidfile="$dir/$name.pid"
    [ -f "$pidfile" ] || continue
    pid=$(cat "$pidfile")
    if kill "$pid" 2>/dev/null; then
      for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
      kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$pidfile"
  done
}

start_munge() {
  # One munged per machine: reuse a running one, else start it as the munge user.
  if munge -n </dev/null >/dev/null 2>&1; then
    return
  fi
  install -d -o munge -g munge -m 0755 /run/munge
  install -d -o munge -g munge -m 0700 /var/lib/munge /var/log/munge
  [ -s /etc/munge/munge.key ] || { echo "local-cluster: /etc/munge/munge.key missing (is munge installed?)" >&2; exit 1; }
  runuser -u munge -- /usr/sbin/munged --pid-file=/run/munge/avs-munged.pid
  for _ in $(seq 50); do munge -n </dev/null >/dev/null 2>&1 && break; sleep 0.1; done
  munge -n </dev/null >/dev/null || { echo "local-cluster: munged did not come up" >&2; exit 1; }
  cp /run/munge/avs-munged.pid "$dir/munged.pid"
}

write_conf() {
  local host user cpus mem
  host=$(hostname -s)
  user=$(id -un)
  cpus=$(nproc)
  mem=$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)
  mkdir -p "$dir/state" "$dir/spool"
  cat >"$conf" <<CONF
ClusterName=avs
SlurmctldHost=$host
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
# Job credentials live 10 s (default 120): this is also how long a requeued job waits
# before it may start again.
AuthInfo=cred_expire=10
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
JobRequeue=1
MpiDefault=none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=avs Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
}

case "$cmd" in
  start)
    mkdir -p "$dir"
    stop
    start_munge
    write_conf
    export SLURM_CONF="$conf"
    # -D keeps each daemon in the foreground of its own background process; -c starts
    # the controller with a clean state (no jobs of an earlier run).
    setsid /usr/sbin/slurmctld -D -c -f "$conf" >>"$dir/slurmctld.out" 2>&1 &
    setsid /usr/sbin/slurmd -D -f "$conf" >>"$dir/slurmd.out" 2>&1 &
    for _ in $(seq 100); do
      if sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
        echo "export SLURM_CONF=$conf"
        exit 0
      fi
      sleep 0.2
    done
    echo "local-cluster: the node did not become idle in 20 s; logs in $dir" >&2
    tail -n 20 "$dir"/slurmctld.log "$dir"/slurmd.log >&2 2>/dev/null || true
    stop
    exit 1
    ;;
  stop)
    stop
    ;;
  *)
    echo "usage: local-cluster.sh start|stop DIR" >&2
    exit 2
    ;;
esac
