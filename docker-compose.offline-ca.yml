# The deployment of docker-compose.yml from identities issued elsewhere (docs/deployment.md,
# "Compose with identities generated elsewhere"): no CA key on this host, nor in any volume.
# Written by `diffusion deploy compose` with the compose file.
#
#   diffusion certs init --config config/docker/network.toml --out ca        # on the CA machine
#   for id in router-a router-b control dashboard node-1 node-2 node-3 node-4 node-5 node-6 node-7 sensor-2; do
#     diffusion certs issue --config config/docker/network.toml --identity $id --ca-key ca/ca.key --out ids
#   done                                                    # then copy ids/ (never ca/) here
#   IDENTITIES=$PWD/ids docker compose -f docker-compose.yml -f docker-compose.offline-ca.yml up -d
#
# Each identity's directory is bind-mounted read-only in place of its volume; the one-shot
# `certs` service generates nothing and only lists what it sees and when it expires
# (`certs renew --dry-run`, which needs no CA key). The API token is ids/control/token.
services:
  certs:
    command: ["certs", "renew", "--dry-run", "--out", "/certs", "--within-days", "30"]
    volumes:
      - ${IDENTITIES:?set IDENTITIES to the directory of the issued identities}/router-a:/certs/router-a:ro
      - ${IDENTITIES}/router-b:/certs/router-b:ro
      - ${IDENTITIES}/control:/certs/control:ro
      - ${IDENTITIES}/dashboard:/certs/dashboard:ro
      - ${IDENTITIES}/node-1:/certs/node-1:ro
      - ${IDENTITIES}/node-2:/certs/node-2:ro
      - ${IDENTITIES}/node-3:/certs/node-3:ro
      - ${IDENTITIES}/node-4:/certs/node-4:ro
      - ${IDENTITIES}/node-5:/certs/node-5:ro
      - ${IDENTITIES}/node-6:/certs/node-6:ro
      - ${IDENTITIES}/node-7:/certs/node-7:ro
      - ${IDENTITIES}/sensor-2:/certs/sensor-2:ro
  router-a:
    volumes: ["${IDENTITIES}/router-a:/certs/router-a:ro"]
  router-b:
    volumes: ["${IDENTITIES}/router-b:/certs/router-b:ro"]
  control:
    volumes: ["${IDENTITIES}/control:/certs/control:ro"]
  dashboard:
    volumes: ["${IDENTITIES}/dashboard:/certs/dashboard:ro"]
  node1:
    volumes: ["${IDENTITIES}/node-1:/certs/node-1:ro"]
  node2:
    volumes: ["${IDENTITIES}/node-2:/certs/node-2:ro"]
  node3:
    volumes: ["${IDENTITIES}/node-3:/certs/node-3:ro"]
  node4:
    volumes: ["${IDENTITIES}/node-4:/certs/node-4:ro"]
  node5:
    volumes: ["${IDENTITIES}/node-5:/certs/node-5:ro"]
  node6:
    volumes: ["${IDENTITIES}/node-6:/certs/node-6:ro"]
  node7:
    volumes: ["${IDENTITIES}/node-7:/certs/node-7:ro"]
  sensor2:
    volumes: ["${IDENTITIES}/sensor-2:/certs/sensor-2:ro"]
