"""The live protocol of a running fleet: the coordinator loop, membership and rejoin, live
switching, the lockstep grant, announcements, telemetry, the journal and resume, results."""
