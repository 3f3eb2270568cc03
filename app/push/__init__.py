"""Sensor Logger's HTTP Push: a phone streams its recording while it records, and each
session becomes a trip (a push URL per device, the messages stored as they come, sessions
closed by the sweep once quiet)."""
