"""Simulated phones as a contributor's app is one: they register as devices, upload trips
and poll them, over HTTP (``phone.py``); and a fleet of them driving a simulated town
(``pavetrace fleet``, ``run.py``). The test suite's phone client is ``phone.Phone``."""
