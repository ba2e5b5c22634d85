#!/bin/sh
# in-cgroup.sh DIR COMMAND...: move this shell into the cgroup DIR (v1 or v2), then exec COMMAND,
# so that the command's pid is this one's and it starts inside the cgroup.
set -e
echo $$ >"$1/cgroup.procs"
shift
exec "$@"
