"""How long a link waits, in a module of its own so the CLI can show the defaults without
importing cflib."""

# how long a connection may go with nothing heard: a first one downloads the whole TOC (some
# 900 entries on the current firmware) and every parameter value, one round trip each, which
# a busy machine stretches far, so the limit is on silence, not on the whole (cfclient waits
# without limit)
CONNECT_TIMEOUT_S = 30.0
OPERATION_TIMEOUT_S = 5.0  # one parameter set, memory read or log-block answer
