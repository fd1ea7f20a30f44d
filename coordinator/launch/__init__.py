"""Starting a fleet: the launch plan (pure data), the supervisor of its processes, the run
command, fault injection, live status, topologies, the secure set-up, routers and PKI."""
