# SPDX-License-Identifier: Apache-2.0
"""Managed (lifecycle) nodes: configure, activate, deactivate, cleanup and shutdown.

The stepping nodes of the graph (the sites, the observers, the delay relay, the recorder)
are ``rclpy.lifecycle.LifecycleNode`` s built on :class:`ManagedNode`, driven through the
standard ``lifecycle_msgs`` services (``~/change_state``, ``~/get_state``; the command
line is ``fcev lifecycle``):

* construction declares ``autostart`` and builds only what must outlive a cleanup (the
  sites' e-stop input, :mod:`fcev_common.estop`);
* **configure** declares, reads and checks the parameters and builds the node: models,
  compiled kernels, publishers, subscriptions, the stepper. A bad value fails the
  transition with the message naming the parameter and the allowed range, logged; the
  node stays unconfigured;
* **activate** starts stepping, at the common start ``start_time_s`` where one is given
  (the stepper's ``ready``); activating again after a deactivation resumes normal
  operation;
* **deactivate** puts the node in its safe state (the sites keep stepping in it, so the
  other site keeps its link and reads ``safe_state`` in the coupling status);
* **cleanup** and **shutdown** destroy every publisher, subscription, service, client and
  timer that configure and activate created, and remove the parameter callbacks they
  added (:class:`fcev_common.parameters.LiveParameters`), after the node's
  :meth:`ManagedNode.release` (files closed, threads stopped). A process whose every node
  is a finalized managed node ends (:func:`fcev_common.entry.run_nodes`).

With ``autostart`` (the default) the node configures and activates itself at start, as
before the nodes were managed: :func:`fcev_common.entry.run_nodes` calls
:meth:`ManagedNode.autostart`, whose failure stops the process at start with the message
and exit code 2, so ``fcev run``, the tests and the two-host harness need no manager.
"""

from __future__ import annotations

from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from fcev_common.parameters import ConfigError, Param, declare

__all__ = ['AUTOSTART', 'ManagedNode']

#: The parameter that makes a managed node configure and activate itself at start.
AUTOSTART = Param(
    'autostart',
    True,
    'Configure and activate at start; false waits in the '
    'unconfigured state for the lifecycle transitions (fcev lifecycle) [-].',
)

_SUCCESS = TransitionCallbackReturn.SUCCESS
_FAILURE = TransitionCallbackReturn.FAILURE
_ERROR = TransitionCallbackReturn.ERROR


class ManagedNode(LifecycleNode):
    """A lifecycle node with the platform's conventions (see the module documentation).

    Subclasses implement :meth:`configure` and may override :meth:`activate`,
    :meth:`deactivate` and :meth:`release`. A :class:`ConfigError` or ``ValueError``
    they raise fails the transition with its message.

    Attributes
    ----------
    active : bool
        The node is in the active state (between activate and deactivate).
    started : bool
        The node has been activated since it was configured (it steps).
    finalized : bool
        The node went through shutdown.
    transition_error : str or None
        Why the last transition failed.
    """

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.active = False
        self.started = False
        self.finalized = False
        self.transition_error: str | None = None
        self._autostart = declare(self, (AUTOSTART,))[AUTOSTART.name]
        self._autostarting = False
        self._unexpected: BaseException | None = None
        self._kept: set[int] | None = None
        self._parameter_callbacks: list[tuple[Any, Any]] = []

    # -- what a node implements ---------------------------------------------------
    def configure(self) -> None:
        """Declare and check the parameters, build the node (raise ConfigError)."""
        raise NotImplementedError

    def activate(self) -> None:
        """Start stepping (first activation) or leave the safe state (later ones)."""

    def deactivate(self) -> None:
        """Enter the safe state."""

    def release(self) -> None:
        """Close files and stop threads before the entities are destroyed."""

    @property
    def state(self) -> str:
        """Label of the lifecycle state (``unconfigured``, ``inactive``, ``active``, ...)."""
        return self._state_machine.current_state[1]

    # -- start without a manager ----------------------------------------------------
    def autostart(self) -> None:
        """Configure and activate now if ``autostart`` is set.

        Raises
        ------
        ConfigError
            A transition failed; the message is the node's (parameter and range).
        """
        if not self._autostart:
            self.get_logger().info('unconfigured: waiting for the lifecycle transitions')
            return
        self._autostarting = True
        try:
            for trigger in (self.trigger_configure, self.trigger_activate):
                if trigger() != _SUCCESS:
                    if self._unexpected is not None:
                        raise self._unexpected
                    raise ConfigError(self.transition_error)
        finally:
            self._autostarting = False
        # also the process's first log line, which costs rclpy tens of ms: here, not in a step
        self.get_logger().info('configured and active (autostart)')

    def close(self) -> None:
        """Release the node on the process's way out (any state)."""
        self._release_all()

    # -- transitions --------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._kept = self._entity_ids()
        return self._run('configure', self.configure, on_failure=self._release_all)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True  # a first step that runs within activate() is an active one
        result = self._run('activate', self.activate)
        self.active = result == _SUCCESS
        self.started = self.started or self.active
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return self._run('deactivate', self.deactivate)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run('cleanup', self._release_all)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.finalized = True
        return self._run('shutdown', self._release_all)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release_all()
        return _SUCCESS

    def _run(self, name: str, action: Any, on_failure: Any = None) -> TransitionCallbackReturn:
        self.transition_error = None
        try:
            action()
        except (ConfigError, ValueError) as err:
            self.transition_error = str(err)
            if on_failure is not None:
                on_failure()
            if not self._autostarting:  # a start without a manager prints it once, and exits
                self.get_logger().error(f'{name} failed: {err}')
            return _FAILURE
        except Exception as err:  # noqa: BLE001 -- rclpy would swallow it without a trace
            self._unexpected = err
            self.transition_error = f'{type(err).__name__}: {err}'
            self.get_logger().error(f'{name} failed: {self.transition_error}')
            return _ERROR
        if not self._autostarting:
            self.get_logger().info(f'{name}: done')
        return _SUCCESS

    # -- resources ----------------------------------------------------------------
    def _track(self, callback: Any, remove: Any) -> None:
        """Remember a parameter callback added while configured, to remove it on release
        (rclpy adds its own during construction, before this node's attributes exist)."""
        if getattr(self, '_kept', None) is not None:
            self._parameter_callbacks.append((callback, remove))

    def add_pre_set_parameters_callback(self, callback: Any) -> None:
        self._track(callback, self.remove_pre_set_parameters_callback)
        super().add_pre_set_parameters_callback(callback)

    def add_on_set_parameters_callback(self, callback: Any) -> Any:
        self._track(callback, self.remove_on_set_parameters_callback)
        return super().add_on_set_parameters_callback(callback)

    def add_post_set_parameters_callback(self, callback: Any) -> Any:
        self._track(callback, self.remove_post_set_parameters_callback)
        return super().add_post_set_parameters_callback(callback)

    def _entities(self) -> list[tuple[Any, Any]]:
        """(entity, destroy method) of every entity the node holds now."""
        return (
            [(e, self.destroy_timer) for e in self.timers]
            + [(e, self.destroy_subscription) for e in self.subscriptions]
            + [(e, self.destroy_publisher) for e in self.publishers]
            + [(e, self.destroy_service) for e in self.services]
            + [(e, self.destroy_client) for e in self.clients]
        )

    def _entity_ids(self) -> set[int]:
        return {id(e) for e, _ in self._entities()}

    def _release_all(self) -> None:
        """:meth:`release`, then destroy what was created since configure began."""
        if self._kept is None:
            return
        self.release()
        for callback, remove in self._parameter_callbacks:
            remove(callback)
        self._parameter_callbacks.clear()
        for entity, destroy in self._entities():
            if id(entity) not in self._kept:
                destroy(entity)
        self._kept = None
        self.active = self.started = False
