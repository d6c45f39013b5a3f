"""How long a link waits, in a module of its own so the CLI can show the defaults without
importing cflib."""

# a first connection downloads the whole TOC (some 900 entries on the current firmware) and
# every parameter value, one round trip each: seconds on a good link, many more on a busy one
# (cfclient waits without limit)
CONNECT_TIMEOUT_S = 30.0
OPERATION_TIMEOUT_S = 5.0  # one parameter set, memory read or log-block answer
