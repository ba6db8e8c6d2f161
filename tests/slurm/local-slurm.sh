#!/usr/bin/env bash
# A single-node SLURM on loopback for kinevo's tests: Debian's slurmctld, slurmd and munge,
# downloaded and unpacked into a folder (no system install, no systemd), run as root.
#
#   tests/slurm/local-slurm.sh start DIR   # prints `export ...` lines for SLURM_CONF and PATH
#   tests/slurm/local-slurm.sh stop DIR
#
# The packages are cached in $KINEVO_SLURM_CACHE (default target/slurm-debs).
set -euo pipefail

cmd=${1:?usage: local-slurm.sh start|stop DIR}
dir=$(realpath -m "${2:?usage: local-slurm.sh start|stop DIR}")
here=$(cd "$(dirname "$0")" && pwd)
cache=${KINEVO_SLURM_CACHE:-$here/../../target/slurm-debs}
packages=(slurmctld slurmd slurm-client munge libmunge2 slurm-wlm-basic-plugins libhwloc15 liblua5.1-0)

stop() {
  for pid in "$dir"/run/*.pid; do
    [ -e "$pid" ] || continue
    kill "$(cat "$pid" 2>/dev/null)" 2>/dev/null || true
  done
  sleep 0.5
  for pid in "$dir"/run/*.pid; do
    [ -e "$pid" ] || continue
    kill -9 "$(cat "$pid" 2>/dev/null)" 2>/dev/null || true
    rm -f "$pid"
  done
}

if [ "$cmd" = stop ]; then
  stop
  exit 0
fi
[ "$cmd" = start ] || { echo "usage: local-slurm.sh start|stop DIR" >&2; exit 2; }
[ "$(id -u)" = 0 ] || { echo "local-slurm.sh: needs root (slurmd runs jobs as their users)" >&2; exit 1; }

# 1. Packages: downloaded once, unpacked per cache.
# Several test clusters may start at once: one of them fetches, the others wait for it.
mkdir -p "$cache"
exec 9>"$cache/.lock"
flock 9
if [ ! -e "$cache/.unpacked" ]; then
  (cd "$cache" && { apt-get download "${packages[@]}" >/dev/null 2>&1 || { apt-get update -qq >/dev/null && apt-get download "${packages[@]}" >/dev/null; }; })
  rm -rf "$cache/root" && mkdir -p "$cache/root"
  for deb in "$cache"/*.deb; do dpkg -x "$deb" "$cache/root"; done
  touch "$cache/.unpacked"
fi
flock -u 9
exec 9>&-
root=$cache/root
lib=$root/usr/lib/x86_64-linux-gnu
export LD_LIBRARY_PATH=$lib:$lib/slurm-wlm${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
export PATH=$root/usr/bin:$root/usr/sbin:$PATH

# 2. munge, on its own socket.
mkdir -p "$dir"/{munge,run,log,state,spool}
chmod 700 "$dir/munge"
[ -e "$dir/munge/munge.key" ] || mungekey -c -k "$dir/munge/munge.key" >/dev/null
socket=$dir/munge/munge.socket
munged -F -f --socket="$socket" --key-file="$dir/munge/munge.key" --pid-file="$dir/run/munged.pid" \
  --log-file="$dir/log/munged.log" --seed-file="$dir/munge/seed" >/dev/null 2>&1 &
echo $! >"$dir/run/munged-bg.pid"

# 3. slurm.conf: one node on loopback, ports free on this machine.
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
ctld_port=$(free_port)
slurmd_port=$(free_port)
node=kinevo-node
cpus=$(nproc)
cat >"$dir/slurm.conf" <<CONF
ClusterName=kinevo-test
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$socket
CredType=cred/munge
PluginDir=$lib/slurm-wlm
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SwitchType=switch/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SlurmdParameters=config_overrides
ReturnToService=2
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/run/slurmctld.pid
SlurmdPidFile=$dir/run/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SchedulerType=sched/backfill
MinJobAge=600
KillWait=30
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
CONF
export SLURM_CONF=$dir/slurm.conf

# 4. The daemons, in the foreground of background processes.
for _ in $(seq 50); do [ -S "$socket" ] && break; sleep 0.1; done
slurmctld-wlm -D -i -f "$SLURM_CONF" >"$dir/log/slurmctld.out" 2>&1 &
echo $! >"$dir/run/slurmctld-bg.pid"
slurmd-wlm -D -N "$node" -f "$SLURM_CONF" -d "$root/usr/sbin/slurmstepd-wlm" >"$dir/log/slurmd.out" 2>&1 &
echo $! >"$dir/run/slurmd-bg.pid"

# 5. Ready when the node is idle.
for _ in $(seq 100); do
  if sinfo -h -N -o '%T' 2>/dev/null | grep -q idle; then
    echo "export SLURM_CONF=$SLURM_CONF"
    echo "export PATH=$root/usr/bin:\$PATH"
    echo "export LD_LIBRARY_PATH=$LD_LIBRARY_PATH"
    exit 0
  fi
  sleep 0.2
done
echo "local-slurm.sh: the node did not come up; see $dir/log" >&2
tail -n 20 "$dir"/log/*.log "$dir"/log/*.out >&2 || true
stop
exit 1
