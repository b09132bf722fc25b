"""seasnake replay: the trial database and the online transitions as a service (after Reverb).

**Reaching it.** :class:`~seasnake.services.replay.client.ReplayClient` is the only way any
process reaches replay::

    replay = ReplayClient(session, Keys(namespace))
    replay.insert(arrays, actor_id="a", seq=0, env_id="Pendulum-v1")        # acked, durable
    stream = replay.transition_stream("a", "env", "Pendulum-v1", first_seq=seq0)
    stream.send(arrays)                                                    # fire and forget
    header, batch = replay.sample_transitions(count=256, env_id="Pendulum-v1", wait_s=10)
    header, episodes = replay.sample_episodes(count=32, window=2)
    replay.upload_trials([trial], actor_id="rec", seq=1)

**Tables** (:mod:`~seasnake.services.replay.tables`, in the manner of Reverb's
``Table(sampler, remover, max_size, rate_limiter, signature)``). The server routes; tables do
the work. A :class:`~seasnake.services.replay.tables.Table` is composed from

- a store (:mod:`.stores`, one interface: ``TransitionStore`` or ``TrialStore``): the items,
  a capacity in items and in bytes (``max_size``, ``max_bytes``; FIFO removal, files stay),
  and a signature (:mod:`.signature`): dtype, shape and finite bounds of every field, from the
  transition schema (``common/messages/transition.py``) and any gymnasium observation and
  action space (``Table.from_spaces``) or from a first batch; every insert is checked against
  it and rejections are counted by reason;
- a sampler (:mod:`.samplers`): ``UniformTransitionSampler`` or ``UniformEpisodeSampler``;
- a rate limiter (:mod:`.rate_limiter`): ``MinSize`` or ``SampleToInsertRatio``, validated at
  construction.

A server holds the episode table (``episodes``, the trials) and one transition table per env id,
declared in ``SEASNAKE_REPLAY_TABLES`` or made on the env id's first insert::

    table = Table.from_spaces("Pendulum-v1", env.observation_space, env.action_space,
                              max_size=100_000, max_bytes=64 << 20,
                              rate_limiter=SampleToInsertRatio(8.0, 1000, error_buffer=64))
    table.check(block); table.insert([block])
    if table.rate_limiter.acquire(256, timeout=1.0):
        header, arrays = table.sample(TransitionRequest(count=256), rng)

**Modules**, one concept each:

- ``client``: the calls other processes make; ``server``: lifecycle and routing;
- ``tables`` / ``stores`` / ``samplers`` / ``rate_limiter`` / ``signature``: what a table is
  made of;
- ``writer``: the insert path (check, deduplicate, group commit, ack);
- ``trial_path``: trial uploads and ingests into the episode table;
- ``storage``: rotating MCAP segments (group-commit fsync before acks) and trial files;
- ``records``: the documented JSON schema of one stored transition batch;
- ``validation``: the frame limits every insert passes before its table's signature;
- ``seen_keys``: idempotency by ``(actor_id, seq)``;
- ``recovery``: rebuilding from the data directory, repairing torn segments, quarantine;
- ``index``: in-memory sampling indexes (FIFO-bounded transitions, trials);
- ``ingest``: paths (``.mcap`` databases, ``.snake`` logs, folders) to trials;
- ``metrics``: counters and rates for the status; ``settings``: ``SEASNAKE_REPLAY_*``.

The wire (keys, payloads, who may publish) is in ``docs/protocol.md``.
"""
