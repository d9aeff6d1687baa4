"""Talking to other firmware (MAVLink autopilot, serial projector). Never imports edge."""
