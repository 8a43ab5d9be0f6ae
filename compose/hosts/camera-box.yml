# The camera box of the three-host split: the two edge cameras and, standing in for the
# physical world they see, the simulator. Each is a Zenoh client of the workstation's
# router at SIGHTLINE_WORKSTATION_ENDPOINT. See compose/README.md.
#   SIGHTLINE_WORKSTATION_ENDPOINT=tcp/192.168.1.20:7447 \
#     docker-compose -p sightline-cameras -f compose/hosts/camera-box.yml up -d
# The ROS 2 variables of docker-compose.yml apply here too (SIGHTLINE_CAMERA_SOURCE,
# ROS_DOMAIN_ID, SIGHTLINE_{WRIST,EXTERNAL}_{DEPTH,INFO,IMAGE}_TOPIC).
version: "2.4"

x-logging: &logging
  driver: json-file
  options: { max-size: "10m", max-file: "3" }

x-service: &service
  restart: unless-stopped
  read_only: true
  tmpfs: [/tmp]
  logging: *logging
  environment: { RUST_LOG: "info,zenoh=warn" }
  networks: [cameras]

services:
  sim:
    <<: *service
    image: sightline/sim:${SIGHTLINE_TAG:-latest}
    command: ["sim-node", "-c", "/config/zenoh/sim.json5", "-m", "client",
              "-e", "${SIGHTLINE_WORKSTATION_ENDPOINT:?the workstation's router, e.g. tcp/192.168.1.20:7447}",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--scenario", "/config/scenario.toml", "--case", "${SIGHTLINE_CASE:-s1-1}",
              "--duration", "86400", "--start", "planner", "--start-timeout-s", "600",
              "--status-every-s", "10"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-../config/zenoh}:/config/zenoh:ro
      - ${SIGHTLINE_SCENARIO:-../../scenarios/paper.toml}:/config/scenario.toml:ro
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "${SIGHTLINE_WORKSTATION_ENDPOINT:?the workstation's router}",
             "--prefix", "${SIGHTLINE_PREFIX:-sightline}", "--alive", "simulator/sim", "--timeout-ms", "3000"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 10s

  camera-wrist:
    <<: *service
    image: sightline/edge-camera:${SIGHTLINE_TAG:-latest}
    command: ["-c", "/config/zenoh/camera.json5", "-m", "client",
              "-e", "${SIGHTLINE_WORKSTATION_ENDPOINT:?the workstation's router}",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--camera-id", "wrist", "--settings", "/config/camera.toml",
              "--scenario", "/config/scenario.toml",
              "--source", "${SIGHTLINE_CAMERA_SOURCE:-sim}", "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--depth-topic", "${SIGHTLINE_WRIST_DEPTH_TOPIC:-/wrist/depth/image_raw}",
              "--info-topic", "${SIGHTLINE_WRIST_INFO_TOPIC:-/wrist/depth/camera_info}",
              "--image-topic", "${SIGHTLINE_WRIST_IMAGE_TOPIC:-/wrist/color/image_raw}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-../config/zenoh}:/config/zenoh:ro
      - ${SIGHTLINE_SCENARIO:-../../scenarios/paper.toml}:/config/scenario.toml:ro
      - ../config/camera-wrist.toml:/config/camera.toml:ro
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "${SIGHTLINE_WORKSTATION_ENDPOINT:?the workstation's router}",
             "--prefix", "${SIGHTLINE_PREFIX:-sightline}", "--alive", "camera/wrist", "--timeout-ms", "3000"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 10s

  camera-external:
    <<: *service
    image: sightline/edge-camera:${SIGHTLINE_TAG:-latest}
    command: ["-c", "/config/zenoh/camera.json5", "-m", "client",
              "-e", "${SIGHTLINE_WORKSTATION_ENDPOINT:?the workstation's router}",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--camera-id", "external", "--settings", "/config/camera.toml",
              "--scenario", "/config/scenario.toml",
              "--source", "${SIGHTLINE_CAMERA_SOURCE:-sim}", "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--depth-topic", "${SIGHTLINE_EXTERNAL_DEPTH_TOPIC:-/external/depth/image_raw}",
              "--info-topic", "${SIGHTLINE_EXTERNAL_INFO_TOPIC:-/external/depth/camera_info}",
              "--image-topic", "${SIGHTLINE_EXTERNAL_IMAGE_TOPIC:-}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-../config/zenoh}:/config/zenoh:ro
      - ${SIGHTLINE_SCENARIO:-../../scenarios/paper.toml}:/config/scenario.toml:ro
      - ../config/camera-external.toml:/config/camera.toml:ro
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "${SIGHTLINE_WORKSTATION_ENDPOINT:?the workstation's router}",
             "--prefix", "${SIGHTLINE_PREFIX:-sightline}", "--alive", "camera/external", "--timeout-ms", "3000"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 10s

networks:
  cameras: {}
