"""Synthetic underwater rig: bubbles, pattern, caustics, attenuation."""
