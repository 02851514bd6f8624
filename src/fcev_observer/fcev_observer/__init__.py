# SPDX-License-Identifier: Apache-2.0
"""Internet link emulation and delay compensators.

Link emulation (delay, jitter, trace replay, loss) and delay compensators (sliding-surface
observer, extrapolation, model-based), with the delay relay and observer nodes.
"""
