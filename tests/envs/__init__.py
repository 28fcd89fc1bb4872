"""Tests of hrljax.envs: physics, sensors and episode logic of the walls corridor."""
