#!/bin/sh
# Image build step: start one SITL instance until its two processes exchange frames, then stop it. This compiles
# every numba function into $NUMBA_CACHE_DIR (the flight controller's boot-time warm-up flies each controller
# variant), so a container starts in seconds instead of compiling for a minute on a small machine.
set -eu
fcsim sitl --no-mavlink --instance 0 &
sitl=$!
fcsim health --instance 0 --timeout 600
kill -TERM "$sitl"
wait "$sitl"
