# SPDX-License-Identifier: Apache-2.0
"""Node-side utilities shared by the FCEV platform's nodes.

QoS profiles (:mod:`fcev_common.qos`), the lock-step stepping protocol
(:mod:`fcev_common.lockstep`), parameter declaration with descriptors
(:mod:`fcev_common.parameters`) and the node entry point (:mod:`fcev_common.entry`).
"""
