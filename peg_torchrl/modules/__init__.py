"""Networks of the paper (policy, discriminator, value): built on torch and tensordict only.

This package imports neither MuJoCo nor dm_control. Its networks arrive with the
"reusable networks and losses" work; until then it holds nothing.
"""
