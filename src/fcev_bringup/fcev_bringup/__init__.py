# SPDX-License-Identifier: Apache-2.0
"""Configurations, launch files, offline co-simulation engine, experiment runner and the fcev
command line of the FCEV distributed test platform."""
