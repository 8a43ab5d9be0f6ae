# The workstation of the three-host split: the Zenoh router every host connects to, and the
# planner. Its router is published on the host's port SIGHTLINE_WORKSTATION_PORT (7447);
# the camera box and the robot PC connect to it by the address they are given
# (SIGHTLINE_WORKSTATION_ENDPOINT on those hosts). See compose/README.md.
#   docker-compose -p sightline-workstation -f compose/hosts/workstation.yml up -d
version: "2.4"

x-logging: &logging
  driver: json-file
  options: { max-size: "10m", max-file: "3" }

services:
  router:
    image: sightline/router:${SIGHTLINE_TAG:-latest}
    command: ["router", "-c", "/config/zenoh/router.json5", "-l", "tcp/0.0.0.0:7447"]
    ports:
      - "${SIGHTLINE_WORKSTATION_PORT:-7447}:7447"
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-../config/zenoh}:/config/zenoh:ro
    restart: unless-stopped
    read_only: true
    logging: *logging
    networks: [workstation]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/127.0.0.1:7447", "--timeout-ms", "3000"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 5s

  planner:
    image: sightline/planner:${SIGHTLINE_TAG:-latest}
    command: ["-c", "/config/zenoh/planner.json5", "-m", "client", "-e", "tcp/router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--settings", "/config/planner.toml", "--u", "${SIGHTLINE_PLANNER_U:-all}",
              "--ros-domain", "${ROS_DOMAIN_ID:-0}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-../config/zenoh}:/config/zenoh:ro
      - ../config/planner.toml:/config/planner.toml:ro
      - reach-cache:/var/cache/sightline
    environment: { RUST_LOG: "info,zenoh=warn" }
    restart: unless-stopped
    read_only: true
    tmpfs: [/tmp]
    logging: *logging
    networks: [workstation]
    depends_on: [router]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/router:7447", "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
             "--alive", "planner/planner", "--timeout-ms", "3000"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 300s

networks:
  workstation: {}

volumes:
  reach-cache: {}
