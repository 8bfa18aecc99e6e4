#!/bin/bash
# Bring up a real single-node Slurm cluster on this machine (Debian's slurmctld, slurmd
# and munge, as root), for the cluster test in tests/cli/main.rs
# (`slurm_array_sweep_merges_byte_for_byte`). `.ci/run` calls it; by hand:
#   apt-get install -y slurmd slurmctld slurm-client munge
#   sudo examples/cluster/single-node-slurm.sh && sinfo
# It writes /etc/slurm/slurm.conf only when there is none (or it wrote the one there), starts
# munged, slurmctld and slurmd when they are not running, and waits until the node is idle.
# Exit 0 when the cluster takes jobs, 1 (with the reason) otherwise.
set -uo pipefail
fail() { echo "single-node-slurm: $*" >&2; exit 1; }
[ "$(id -u)" = 0 ] || fail "needs root (it writes /etc/slurm and starts daemons)"
for c in munged slurmctld slurmd sinfo sbatch; do
    command -v "$c" >/dev/null || fail "$c is not installed (apt-get install slurmd slurmctld slurm-client munge)"
done
host=$(hostname -s)
conf=/etc/slurm/slurm.conf
marker="# written by auv examples/cluster/single-node-slurm.sh"
if [ ! -e "$conf" ] || grep -qF "$marker" "$conf"; then
    mem=$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)
    cpus=$(nproc)
    mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
    cat > "$conf" <<CONF
$marker
ClusterName=auvci
SlurmctldHost=$host
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
ReturnToService=2
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
MpiDefault=none
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=ci Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
fi
mkdir -p /run/munge && chown munge:munge /run/munge 2>/dev/null
[ -s /etc/munge/munge.key ] || fail "/etc/munge/munge.key is missing (the munge package creates it)"
pgrep -x munged >/dev/null || munged --force 2>/dev/null || fail "munged did not start"
munge -n | unmunge >/dev/null 2>&1 || fail "munge does not authenticate"
pgrep -x slurmctld >/dev/null || slurmctld || fail "slurmctld did not start (see /var/log/slurm/slurmctld.log)"
pgrep -x slurmd >/dev/null || slurmd || fail "slurmd did not start (see /var/log/slurm/slurmd.log)"
for _ in $(seq 1 30); do
    state=$(sinfo -h -N -o '%T' 2>/dev/null | head -n1)
    case "$state" in
        idle|mixed|allocated) echo "single-node-slurm: node $host is $state"; exit 0 ;;
        down*|drain*) scontrol update nodename="$host" state=resume 2>/dev/null ;;
    esac
    sleep 1
done
fail "the node did not become idle in 30 s (state: ${state:-none}; see /var/log/slurm/)"
