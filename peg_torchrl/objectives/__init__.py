"""Losses (discriminator, GAIL, BC): built on torch, tensordict and torchrl only.

This package imports neither MuJoCo nor dm_control. Its losses arrive with the
"reusable networks and losses" work; until then it holds nothing.
"""
