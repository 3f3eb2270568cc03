"""A vehicle simulator for pavetrace's tests, benchmarks and simulated phone clients.

Pure numpy/scipy: roads (ISO 8608 roughness, speed bumps, potholes, the tyre's
envelope), the SMND paper's SDOF quarter car (Newmark), a 4-DOF half car, and
whole phone trips (driver, phone in its holder, accelerometer, GPS).
"""

from app.simulator.quarter import (
    PaperProfile,
    PaperRecording,
    paper_double_bump,
    paper_recording,
    paper_road,
    simulate_sdof,
)

__all__ = [
    "PaperProfile",
    "PaperRecording",
    "paper_double_bump",
    "paper_recording",
    "paper_road",
    "simulate_sdof",
]
