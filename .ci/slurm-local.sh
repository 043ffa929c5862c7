#!/usr/bin/env bash
# A one-node Slurm cluster on localhost, for the real-Slurm test (tests/slurm.rs,
# `real_slurm_*`): Debian's slurm-wlm and munge, run as root without systemd.
#
#   .ci/slurm-local.sh start DIR   # slurm.conf in DIR, munged + slurmctld + slurmd, node idle
#   .ci/slurm-local.sh stop DIR    # ends the daemons this script started (by their pid files)
#
# MpiDefault=pmix: a plain `srun` of an MPI task wires up OpenMPI (Debian builds both with
# PMIx). `start` exits non-zero, saying why, when a daemon cannot run here (the caller then skips
# the test); on success it prints the lines `SLURM_CONF=...` and `partition=...`. Every path
# is under DIR, so a second start after a stop begins clean; a start while the daemons of
# DIR still run reuses them.
set -euo pipefail
cmd=${1:?usage: slurm-local.sh start|stop DIR}
dir=${2:?usage: slurm-local.sh start|stop DIR}
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
conf=$dir/slurm.conf
partition=local

alive() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

stop() {
  for p in "$dir/run/slurmd.pid" "$dir/run/slurmctld.pid" "$dir/run/munged.pid"; do
    if alive "$p"; then
      pid=$(cat "$p")
      kill "$pid" 2>/dev/null || true
      for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
      kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$p"
  done
}

fail() {
  echo "slurm-local: $*" >&2
  for f in "$dir"/log/*.log; do
    [ -s "$f" ] && { echo "--- end of $f" >&2; tail -n 15 "$f" >&2; }
  done
  stop
  exit 1
}

case $cmd in
stop)
  stop
  exit 0
  ;;
start) ;;
*) echo "usage: slurm-local.sh start|stop DIR" >&2; exit 2 ;;
esac

for exe in munged munge unmunge slurmctld slurmd sinfo sbatch; do
  command -v "$exe" >/dev/null || fail "$exe is not installed (apt-get install slurm-wlm munge)"
done
mkdir -p "$dir"/{state,spool,log,run} /run/munge
host=$(hostname -s)
cpus=$(nproc)

# munged refuses a root-owned setup unless forced; its key comes with the package.
if ! alive "$dir/run/munged.pid"; then
  [ -s /etc/munge/munge.key ] || fail "no /etc/munge/munge.key (reinstall munge)"
  munged --force --pid-file="$dir/run/munged.pid" --log-file="$dir/log/munged.log" \
    --seed-file="$dir/run/munged.seed" 2>>"$dir/log/munged.log" || fail "munged did not start"
fi
for _ in $(seq 50); do echo ping | munge 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
echo ping | munge | unmunge >/dev/null 2>&1 || fail "munge cannot encode and decode a credential"

cat >"$conf.tmp" <<EOF
# A one-node cluster on localhost, written by .ci/slurm-local.sh.
ClusterName=dembal-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/run/slurmctld.pid
SlurmdPidFile=$dir/run/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
MpiDefault=pmix
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
SlurmctldTimeout=30
SlurmdTimeout=60
NodeName=$host CPUs=$cpus State=UNKNOWN
PartitionName=$partition Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
mv "$conf.tmp" "$conf"
export SLURM_CONF=$conf

if ! alive "$dir/run/slurmctld.pid"; then
  slurmctld -f "$conf" -i 2>>"$dir/log/slurmctld.log" || fail "slurmctld did not start"
fi
for _ in $(seq 100); do sinfo -h >/dev/null 2>&1 && break; sleep 0.2; done
sinfo -h >/dev/null 2>&1 || fail "slurmctld does not answer"
if ! alive "$dir/run/slurmd.pid"; then
  slurmd -f "$conf" 2>>"$dir/log/slurmd.log" || fail "slurmd did not start"
fi
state=
for _ in $(seq 150); do
  state=$(sinfo -h -n "$host" -o %t 2>/dev/null | head -n 1)
  case $state in idle | mix | alloc) break ;; esac
  sleep 0.2
done
case $state in
idle | mix | alloc) ;;
*) fail "node $host is '${state:-unknown}', not idle, after 30 s" ;;
esac
echo "SLURM_CONF=$conf"
echo "partition=$partition"
