# Copyright 2026 The dob_servo Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
A lean single-threaded executor for the dob_servo nodes.

rclpy 7.1.6's ``SingleThreadedExecutor`` rebuilds its wait set in Python on
every wake-up (filtering every subscription, timer, service, guard condition
and QoS-event waitable of every node, entering each handle in an
``ExitStack``, allocating a new ``WaitSet``), wraps each callback in a
``Task`` coroutine, and triggers its own guard condition after every callback,
so each callback costs a second, empty wake-up. In the lockstep loop that
overhead, not the callbacks or the middleware, dominated the step time.

:class:`LeanExecutor` keeps the same semantics for what the nodes use and
services the same entities (subscriptions, timers, services, clients, guard
conditions, waitables such as the QoS event handlers, tasks from
``create_task``, the executor's own and the SIGINT guard conditions), but

- builds the entity lists and the ``WaitSet`` once and reuses them until the
  executor is woken (``Node`` wakes it whenever an entity is created or
  destroyed, ``add_node``/``remove_node`` too); the handles stay entered
  while cached, so nothing is freed under the wait set, and are released
  when the entities change or :meth:`spin` ends;
- calls plain-function callbacks directly (coroutine callbacks still run as
  rclpy ``Task`` objects, resumed by the loop);
- does not trigger a guard condition after each callback;
- ends ``spin`` as soon as the SIGINT guard condition fires, and never waits
  longer than :data:`SPIN_WAIT_LIMIT_NS` at a time, so a stop signal cannot be
  missed between the wake-up and rclpy's Python-level SIGTERM handler;
- takes one message (request, response) per ready entity per wake-up, in
  rclpy's order (per node: timers, subscriptions, guard conditions,
  clients, services), like the stock executor;
- leaves out the subscriptions marked with :func:`poll_subscription`, whose
  owner takes the messages itself with :func:`take_messages` (the realtime
  plant's stepping thread).

Callback groups are not consulted: with one thread and synchronous
callbacks, nothing ever runs concurrently, which is all a callback group can
prevent. The nodes of this package use no coroutine callbacks.
"""

from contextlib import ExitStack
import inspect

from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.task import Task
from rclpy.utilities import timeout_sec_to_nsec

__all__ = ['LeanExecutor', 'poll_subscription', 'SPIN_WAIT_LIMIT_NS', 'take_messages']

#: Longest single wait of :meth:`LeanExecutor.spin` (ns): a stop signal whose
#: handler has not run yet is seen within this time at the latest.
SPIN_WAIT_LIMIT_NS = 500_000_000

_POLLED = '_dob_servo_polled'


def poll_subscription(subscription):
    """
    Leave `subscription` out of :class:`LeanExecutor`'s wait set; return it.

    Its messages then wait in the middleware's history (its QoS depth) until
    the owner takes them with :func:`take_messages`, from any one thread; its
    callback is never called. Its QoS event handlers are left out too: they
    share the reader's status condition, which stays triggered while data
    waits, so waiting on them would spin. Mark it right after creating it,
    before the executor next waits.
    """
    for entity in (subscription, *subscription.event_handlers):
        setattr(entity, _POLLED, True)
    return subscription


def take_messages(subscription, with_info=False):
    """
    Take every message queued on `subscription`, oldest first.

    Parameters
    ----------
    subscription : rclpy.subscription.Subscription
        A subscription marked with :func:`poll_subscription`.
    with_info : bool
        Return ``(message, info)`` pairs, `info` rclpy's message info
        (``received_timestamp``: ns of the system clock, ...).

    Returns
    -------
    list
        The messages (empty when none is queued or the subscription is
        destroyed).

    """
    messages = []
    handle = subscription.handle
    try:
        with handle:
            while True:
                taken = handle.take_message(subscription.msg_type, subscription.raw)
                if taken is None:
                    return messages
                messages.append(taken if with_info else taken[0])
    except InvalidHandle:
        return messages


class _WaitPlan:
    """The cached entities of all nodes and the wait set built for them."""

    def __init__(self, executor):
        self.stack = ExitStack()
        self.nodes = []
        self.waitables = []
        try:
            self._build(executor)
        except BaseException:
            self.stack.close()
            raise

    def _enter(self, handle):
        try:
            self.stack.enter_context(handle)
            return True
        except InvalidHandle:
            return False

    def _build(self, executor):
        nodes = executor.get_nodes()
        subs, timers, clients, services, guards = [], [], [], [], []
        for node in nodes:
            entry = ([t for t in node.timers if self._enter(t.handle)],
                     [s for s in node.subscriptions
                      if not getattr(s, _POLLED, False) and self._enter(s.handle)],
                     [g for g in node.guards if self._enter(g.handle)],
                     [c for c in node.clients if self._enter(c.handle)],
                     [s for s in node.services if self._enter(s.handle)])
            timers += entry[0]
            subs += entry[1]
            guards += entry[2]
            clients += entry[3]
            services += entry[4]
            waitables = [w for w in node.waitables
                         if not getattr(w, _POLLED, False) and self._enter(w)]
            self.waitables += waitables
            self.nodes.append((node, entry))
        own = [g for g in (executor._guard, executor._sigint_gc)
               if g is not None and self._enter(g.handle)]
        self.stack.enter_context(executor.context.handle)
        counts = [len(subs), len(guards) + len(own), len(timers), len(clients),
                  len(services), 0]
        for waitable in self.waitables:
            extra = waitable.get_num_entities()
            counts[0] += extra.num_subscriptions
            counts[1] += extra.num_guard_conditions
            counts[2] += extra.num_timers
            counts[3] += extra.num_clients
            counts[4] += extra.num_services
            counts[5] += extra.num_events
        self.wait_set = _rclpy.WaitSet(*counts, executor.context.handle)
        self.handles = (
            [(self.wait_set.add_subscription, s.handle) for s in subs]
            + [(self.wait_set.add_guard_condition, g.handle) for g in guards + own]
            + [(self.wait_set.add_timer, t.handle) for t in timers]
            + [(self.wait_set.add_client, c.handle) for c in clients]
            + [(self.wait_set.add_service, s.handle) for s in services])
        self.own_guard = executor._guard.handle.pointer if executor._guard else None
        self.signal_guard = (executor._sigint_gc.handle.pointer
                             if executor._sigint_gc else None)

    def wait(self, timeout_nsec):
        """Wait; return the ready pointers by kind (sets) and the ready waitables."""
        wait_set = self.wait_set
        wait_set.clear_entities()
        for add, handle in self.handles:
            add(handle)
        for waitable in self.waitables:
            waitable.add_to_wait_set(wait_set)
        wait_set.wait(timeout_nsec)
        ready = {kind: set(wait_set.get_ready_entities(kind)) for kind in (
            'subscription', 'guard_condition', 'timer', 'client', 'service')}
        ready_waitables = [w for w in self.waitables if w.is_ready(wait_set)]
        return ready, ready_waitables

    def close(self):
        """Release the handles (deferred destructions happen now)."""
        self.stack.close()


class LeanExecutor(SingleThreadedExecutor):
    """
    Single-threaded executor with a cached wait set and direct callback calls.

    A drop-in for ``SingleThreadedExecutor`` in :func:`~dob_servo.runtime.node.run_node`:
    ``spin()`` ends on executor shutdown and raises
    ``ExternalShutdownException`` when the context is shut down (SIGINT,
    SIGTERM), and exceptions from callbacks propagate out of ``spin()``.
    """

    def __init__(self, *, context=None):
        """Create the executor (``context``: None for the default context)."""
        super().__init__(context=context)
        self._plan = None
        self._runners = (('timer', self._run_timer), ('subscription', self._run_subscription),
                         ('guard_condition', self._run_guard), ('client', self._run_client),
                         ('service', self._run_service))

    # -- public API -----------------------------------------------------------
    def spin(self):
        """Execute callbacks until shutdown, reusing the wait set between wake-ups."""
        try:
            while self._context.ok() and not self._is_shutdown:
                self._spin_once_cached(SPIN_WAIT_LIMIT_NS)
        finally:
            self._release()

    def spin_once(self, timeout_sec=None):
        """Wait once (``timeout_sec`` None or < 0: forever) and run what is ready."""
        try:
            self._spin_once_cached(timeout_sec_to_nsec(timeout_sec))
        finally:
            self._release()

    def shutdown(self, timeout_sec=None):
        """Release the cached wait set and shut down like the stock executor."""
        self._release()
        return super().shutdown(timeout_sec)

    # -- internals ------------------------------------------------------------
    def _release(self):
        plan, self._plan = self._plan, None
        if plan is not None:
            plan.close()

    def _spin_once_cached(self, timeout_nsec):
        if self._tasks:
            self._run_tasks()
        plan = self._plan
        if plan is None:
            plan = self._plan = _WaitPlan(self)
        ready, ready_waitables = plan.wait(timeout_nsec)
        if self._is_shutdown:
            return
        guards_ready = ready['guard_condition']
        if not self._context.ok() or plan.signal_guard in guards_ready:
            # SIGTERM reaches rclpy as a Python handler that shuts the context down
            # only once the main thread runs Python again: if the wake-up came
            # before the handler ran, waiting again would miss the stop.
            raise ExternalShutdownException()
        try:
            self._dispatch(plan, ready, ready_waitables)
        finally:
            if plan.own_guard in guards_ready and self._plan is plan:
                # Woken because entities or nodes changed (or a task was added):
                # rebuild before the next wait. The handles stay valid until here.
                self._release()

    def _dispatch(self, plan, ready, ready_waitables):
        for waitable in ready_waitables:
            self._run_waitable(waitable)
        for _, groups in plan.nodes:
            # Per node, in rclpy's order: timers, subscriptions, guards, clients, services.
            for (kind, run), group in zip(self._runners, groups):
                pointers = ready[kind]
                if pointers:
                    for entity in group:
                        if entity.handle.pointer in pointers:
                            run(entity)

    def _run_guard(self, guard):
        if guard.callback is not None:
            self._call(guard.callback)

    def _call(self, callback, *args):
        """Call a callback; run a coroutine function as a Task resumed by the loop."""
        if inspect.iscoroutinefunction(callback):
            self._start_task(Task(callback, args, executor=self))
            return None
        return callback(*args)

    def _start_task(self, task):
        task()
        if task.done():
            if task.exception() is not None:
                raise task.exception()
        else:
            with self._tasks_lock:
                self._tasks.append((task, None, None))

    def _run_tasks(self):
        with self._tasks_lock:
            tasks = list(self._tasks)
        for task, _, _ in reversed(tasks):
            if not task.executing() and not task.done():
                task()
        with self._tasks_lock:
            self._tasks = [entry for entry in self._tasks
                           if not entry[0].done() and not entry[0].cancelled()]
        for task, _, _ in tasks:
            if task.done() and task.exception() is not None:
                raise task.exception()

    def _run_timer(self, timer):
        try:
            with timer.handle:
                if not timer.handle.is_timer_ready():
                    # rcl may report a cancelled timer as ready.
                    return
                timer.handle.call_timer()
        except InvalidHandle:
            return
        self._call(timer.callback)

    @staticmethod
    def _take(entity, take, *args):
        """Return ``take(*args)`` with the entity's handle held, None if it is destroyed."""
        try:
            with entity.handle:
                return take(*args)
        except InvalidHandle:
            return None

    def _run_subscription(self, sub):
        msg_info = self._take(sub, sub.handle.take_message, sub.msg_type, sub.raw)
        if msg_info is None:
            return
        if sub._callback_type is Subscription.CallbackType.MessageOnly:
            self._call(sub.callback, msg_info[0])
        else:
            self._call(sub.callback, *msg_info)

    def _run_service(self, srv):
        request, header = self._take(srv, srv.handle.service_take_request,
                                     srv.srv_type.Request) or (None, None)
        if header is None:
            return
        if inspect.iscoroutinefunction(srv.callback):
            async def respond():
                response = await srv.callback(request, srv.srv_type.Response())
                srv.send_response(response, header)
            self._start_task(Task(respond, executor=self))
            return
        srv.send_response(srv.callback(request, srv.srv_type.Response()), header)

    def _run_client(self, client):
        header, response = self._take(client, client.handle.take_response,
                                      client.srv_type.Response) or (None, None)
        if header is None:
            return
        try:
            future = client.get_pending_request(header.request_id.sequence_number)
        except KeyError:
            return  # the request was cancelled
        future._set_executor(self)
        future.set_result(response)

    def _run_waitable(self, waitable):
        data = waitable.take_data()
        for future in waitable._futures:
            future._set_executor(self)
        self._start_task(Task(waitable.execute, (data,), executor=self))
