# SPDX-License-Identifier: Apache-2.0
"""Rig emulator: a powertrain component as a bench process (docs/design.md, "Rig seam").

:mod:`fcev_rig.model` is the pure model (actuator, the component with the rig's own
parameters, sensor); :mod:`fcev_rig.rig_node` the node ``rig``, which speaks only the
component's command and measurement topics.
"""
