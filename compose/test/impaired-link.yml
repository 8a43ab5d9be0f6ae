# Test overlay (tests/tests/compose.rs): the robot PC reaches the workstation through an
# impairable relay, so the test can add latency (`docker kill -s USR1 <link>`: +100 ms each
# way; USR2: off) and packet loss (iptables in the relay's network namespace) on the link
# between them, as `tc netem` would on a kernel that has it.
#   docker-compose -f docker-compose.yml -f test/impaired-link.yml up -d
version: "2.4"

services:
  link:
    image: sightline/impaired-link:${SIGHTLINE_TAG:-latest}
    command: ["--listen", "0.0.0.0:7447", "--upstream", "router:7447", "--delay-ms", "100"]
    restart: "no"
    networks:
      - workstation
    depends_on: [router]

  robot-router:
    command: ["router", "-c", "/config/zenoh/robot-router.json5",
              "-l", "tcp/0.0.0.0:7447", "-e", "tcp/link:7447"]
    depends_on: [link]
