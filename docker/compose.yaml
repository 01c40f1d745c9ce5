# Three fcsim vehicles (instances 0, 1, 2: sysids 1, 2, 3) and a ground-control container that flies the
# fault-injection check on all of them (gcs_scripts.fleet_check) and exits with its verdict.
#
#   docker-compose -f docker/compose.yaml up --abort-on-container-exit --exit-code-from gcs
#   docker-compose -f docker/compose.yaml down
#
# Each vehicle's API link sends to gcs:14540+N (the ground-control container listens there); its GCS link sends
# to the host's 14550 (host.docker.internal), so a QGroundControl on the host sees all three vehicles.
# FCSIM_IMAGE (default fcsim:latest), FCSIM_SPEED, FCSIM_CONTROLLER and FCSIM_GCS_TARGET can be set from the
# calling shell.
version: "3.8"

x-vehicle: &vehicle
  image: ${FCSIM_IMAGE:-fcsim:latest}
  depends_on: [gcs]  # its name must resolve when the vehicle starts sending
  extra_hosts: ["host.docker.internal:host-gateway"]
  stop_grace_period: 5s

services:
  gcs:
    image: ${FCSIM_IMAGE:-fcsim:latest}
    entrypoint: ["python3", "-m", "gcs_scripts.fleet_check"]
    command: ["--vehicles", "3", "--height", "2", "--rotor", "4", "--hold-within", "0.5"]
    healthcheck:
      disable: true
  vehicle0:
    <<: *vehicle
    environment:
      FCSIM_INSTANCE: "0"
      FCSIM_API_TARGET: gcs:14540
      FCSIM_GCS_TARGET: ${FCSIM_GCS_TARGET:-host.docker.internal:14550}
      FCSIM_SPEED: ${FCSIM_SPEED:-1}
      FCSIM_CONTROLLER: ${FCSIM_CONTROLLER:-lqi}
  vehicle1:
    <<: *vehicle
    environment:
      FCSIM_INSTANCE: "1"
      FCSIM_API_TARGET: gcs:14541
      FCSIM_GCS_TARGET: ${FCSIM_GCS_TARGET:-host.docker.internal:14550}
      FCSIM_SPEED: ${FCSIM_SPEED:-1}
      FCSIM_CONTROLLER: ${FCSIM_CONTROLLER:-lqi}
  vehicle2:
    <<: *vehicle
    environment:
      FCSIM_INSTANCE: "2"
      FCSIM_API_TARGET: gcs:14542
      FCSIM_GCS_TARGET: ${FCSIM_GCS_TARGET:-host.docker.internal:14550}
      FCSIM_SPEED: ${FCSIM_SPEED:-1}
      FCSIM_CONTROLLER: ${FCSIM_CONTROLLER:-lqi}
