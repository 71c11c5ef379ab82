"""The differentiable simulator (docs/differentiable.md): a soft laser, a soft belief update and a
soft filter layer with gradients, and the calibration of the laser model against real scans.

Built on ``sim``; the calibration reads real logs through ``bridge``.
"""
