# The robot PC of the three-host split: its own router (the bridge's only peer, which
# reaches the workstation's router at SIGHTLINE_WORKSTATION_ENDPOINT) and the robot bridge.
# See compose/README.md.
#   SIGHTLINE_WORKSTATION_ENDPOINT=tcp/192.168.1.20:7447 \
#     docker-compose -p sightline-robot -f compose/hosts/robot-pc.yml up -d
# The ROS 2 variables of docker-compose.yml apply here too (SIGHTLINE_BRIDGE_BACKEND,
# ROS_DOMAIN_ID, SIGHTLINE_JOINT_STATES_TOPIC, SIGHTLINE_TRAJECTORY_TOPIC).
version: "2.4"

x-logging: &logging
  driver: json-file
  options: { max-size: "10m", max-file: "3" }

services:
  robot-router:
    image: sightline/router:${SIGHTLINE_TAG:-latest}
    command: ["router", "-c", "/config/zenoh/robot-router.json5", "-l", "tcp/0.0.0.0:7447",
              "-e", "${SIGHTLINE_WORKSTATION_ENDPOINT:?the workstation's router, e.g. tcp/192.168.1.20:7447}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-../config/zenoh}:/config/zenoh:ro
    restart: unless-stopped
    read_only: true
    logging: *logging
    networks: [robot]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/127.0.0.1:7447", "--timeout-ms", "3000"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 5s

  robot-bridge:
    image: sightline/robot-bridge:${SIGHTLINE_TAG:-latest}
    command: ["-c", "/config/zenoh/bridge.json5", "-m", "client", "-e", "tcp/robot-router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}", "--settings", "/config/bridge.toml",
              "--backend", "${SIGHTLINE_BRIDGE_BACKEND:-simulated}", "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--joint-states-topic", "${SIGHTLINE_JOINT_STATES_TOPIC:-/joint_states}",
              "--trajectory-topic", "${SIGHTLINE_TRAJECTORY_TOPIC:-/joint_trajectory_controller/joint_trajectory}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-../config/zenoh}:/config/zenoh:ro
      - ../config/bridge.toml:/config/bridge.toml:ro
    environment: { RUST_LOG: "info,zenoh=warn" }
    # Never restarted by the engine (see docker-compose.yml); it comes up Stopped.
    restart: "no"
    stop_grace_period: 10s
    read_only: true
    tmpfs: [/tmp]
    logging: *logging
    networks: [robot]
    depends_on: [robot-router]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/robot-router:7447", "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
             "--alive", "bridge/iiwa", "--fresh", "state/iiwa", "--timeout-ms", "3000"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 10s

networks:
  robot: {}
