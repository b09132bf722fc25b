"""The learner service: one global network behind the bus, updated by one *learner kind*.

Modules (one concept each)::

    client.py            the actors' side: LearnerClient (weights in, gradients out, freshness)
    service.py           the wiring: bus entities, the loop, status, lifecycle
    kind.py              the learner-kind seam: LearnerKind, KINDS, register_kind
    a3c_learner.py       kind "a3c" (default): Adam on actors' A3C gradients (apply.py checks)
    freshness.py         when a gradient is stale: counted in the sender's own updates
    inbox.py             bounded frame queue between Zenoh's threads and the learner thread
    weights_publisher.py learner/weights puts (coalesced) and the frame the get answers
    checkpointing.py     checkpoint cadence, resume, quarantine of unloadable files
    tensorboard.py       scalars from the status document
    status.py            counters and the status JSON; actor_registry.py, sequences.py

Actors use :class:`~seasnake.services.learner.client.LearnerClient` and nothing else of this
package::

    learner = LearnerClient(session, keys, actor_id, kind, same_shape_check(spec), stop=stop)
    learner.wait_ready()
    model = learner.before_gradient()         # the one call before computing a gradient
    learner.push(grad, env_steps=n, episode_returns=returns, stats=stats)

Adding a learning algorithm (a *kind*): subclass :class:`.kind.LearnerKind`
in a module of this package, add one line ``"name": "module:Class"`` to ``kind.KINDS`` (or
decorate the class with ``register_kind``), put its knobs in ``LearnerSettings``, and run it
with ``seasnake learner --kind name`` (``SEASNAKE_LEARNER_KIND``). The wiring does not change.
The contract, as the service uses it:

- ``__init__(settings: LearnerSettings)``: build the weights (from ``settings.model_spec()`` or
  the kind's own network); set ``spec`` (the ``ModelSpec`` actors build from the published
  weights), ``version`` (0, +1 per update) and ``num_params``.
- ``takes_gradients``: ``True`` makes the service subscribe ``learner/gradients`` and call
  ``apply_gradient(packet, arrays) -> Applied`` for each decoded ``GradientPacket`` (raise
  ``Rejected(reason, detail)`` leaving all state untouched; the reason becomes a counter).
  ``False`` (self-driven kinds, e.g. DDPG or Q-learning on replay): the service calls
  ``update(stop) -> int`` in its loop, which makes updates from the kind's own data and returns
  how many (0 when idle; return within ~0.25 s so status, publication and checkpoints run).
- ``connect(session, keys)`` / ``disconnect()``: the bus, once up (open a replay client here).
- ``weights() -> np.ndarray``: the flat float32 parameters to publish after updates.
- ``state() -> LearnerState(model, optimizer_state, counters)`` and ``restore(payload)``: what
  a checkpoint holds (``torch.load(weights_only=True)``-safe values only) and how to continue
  from it; ``restore`` raises ``ModelMismatchError`` for another network.
- ``status() -> dict``: the kind's own fields (the status document's ``learner`` section).

Every call happens on the learner thread, under the service's lock for updates, so a kind needs
no locking of its own. Everything else (inbox bounds, weights publication and its coalescing,
the queryables, actors' liveliness, counters, checkpoint cadence, TensorBoard, the settings
record) is the service's and the same for every kind.
"""
