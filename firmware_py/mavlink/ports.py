"""PX4 SITL's MAVLink ports (instance N): the GCS link is bound to 18570 + N and sends to 14550; the API link is bound
to 14580 + N and sends to 14540 + N. Public: ground-control scripts and tests use these, not the endpoint's
internals."""

GCS_REMOTE_PORT = 14550
GCS_LOCAL_BASE = 18570
API_REMOTE_BASE = 14540
API_LOCAL_BASE = 14580
