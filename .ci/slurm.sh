#!/usr/bin/env bash
# A real single-node Slurm for the test suite (`tests/shard.rs` submits a job array through
# `automoma slurm --submit`). Needs root and Debian's packages.
#   .ci/slurm.sh start   install slurm-wlm and munge, write slurm.conf, start munged, slurmctld, slurmd
#   .ci/slurm.sh stop    stop what start started and remove its state
# Everything it writes lives under $STATE (default /tmp/automoma-slurm) and /etc/slurm/slurm.conf
# (which it backs up and restores).
set -euo pipefail
STATE="${AUTOMOMA_SLURM_STATE:-/tmp/automoma-slurm}"
CONF=/etc/slurm/slurm.conf

# Stops the daemons named: SIGTERM, up to 10 s for them to go, then SIGKILL for any left.
stop_daemons() {
  local d running
  for d in "$@"; do pkill -x "$d" 2>/dev/null || true; done
  for _ in $(seq 1 20); do
    running=0
    for d in "$@"; do pgrep -x "$d" >/dev/null && running=1; done
    [ "$running" = 0 ] && return 0
    sleep 0.5
  done
  for d in "$@"; do pkill -9 -x "$d" 2>/dev/null || true; done
  sleep 0.5
}

start() {
  if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
    apt-get install -y --no-install-recommends slurm-wlm munge >/dev/null 2>&1 \
      || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y --no-install-recommends slurm-wlm munge >/dev/null; }
  fi
  mkdir -p "$STATE"/{spool,state,log,munge-run}
  local host cpus mem
  host="$(hostname -s)"
  cpus="$(nproc)"
  # Memory Slurm may hand out, MiB: what the machine has, less 1 GiB for the system.
  mem=$(( $(awk '/MemTotal/ {print int($2 / 1024)}' /proc/meminfo) - 1024 ))

  # munge: a fresh 1 KiB key, owned by the munge user, mode 400.
  mkdir -p /etc/munge /var/lib/munge /var/log/munge /run/munge
  if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
  fi
  chown -R munge:munge /etc/munge /var/lib/munge /var/log/munge /run/munge
  chmod 400 /etc/munge/munge.key
  chmod 700 /etc/munge
  if ! pgrep -x munged >/dev/null; then
    su -s /bin/sh munge -c "/usr/sbin/munged" || runuser -u munge -- /usr/sbin/munged
  fi

  # Keep a configuration that is not ours, to put back on stop.
  if [ -f "$CONF" ] && ! grep -q "^# Written by automoma's .ci/slurm.sh" "$CONF" && [ ! -f "$STATE/slurm.conf.orig" ]; then
    cp "$CONF" "$STATE/slurm.conf.orig"
  fi
  mkdir -p /etc/slurm
  cat >"$CONF" <<EOF
# Written by automoma's .ci/slurm.sh: one node, this machine, on the loopback address (so no
# name service is needed).
ClusterName=automoma-ci
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
JobRequeue=1
MinJobAge=3600
StateSaveLocation=$STATE/state
SlurmdSpoolDir=$STATE/spool
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/log/slurmctld.log
SlurmdLogFile=$STATE/log/slurmd.log
JobCompType=jobcomp/filetxt
JobCompLoc=$STATE/log/jobcomp.txt
AccountingStorageType=accounting_storage/none
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
  # Daemons a package install may have started run with another configuration: restart them.
  stop_daemons slurmd slurmctld
  /usr/sbin/slurmctld
  /usr/sbin/slurmd
  for _ in $(seq 1 60); do
    if sinfo -h -o '%t' 2>/dev/null | grep -qE '^(idle|mix|alloc)'; then
      sinfo
      return 0
    fi
    sleep 1
  done
  echo "slurm did not come up; its logs:" >&2
  tail -n 40 "$STATE"/log/*.log >&2 || true
  return 1
}

stop() {
  stop_daemons slurmd slurmctld munged
  if [ -f "$STATE/slurm.conf.orig" ]; then cp "$STATE/slurm.conf.orig" "$CONF"; else rm -f "$CONF"; fi
  rm -rf "$STATE"
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
