"""seasnake replay: the trial database and the online transitions as a service (after Reverb).

Small parts, each in its own module:

- ``server``: the Zenoh queryables/subscriber and the threads that serve them;
- ``storage``: rotating MCAP segments (group-commit fsync before acks) and trial files;
- ``records``: the documented JSON schema of one stored transition batch;
- ``validation``: what an acceptable insert is (reason labels for the rest);
- ``seen_keys``: idempotency by ``(actor_id, seq)``;
- ``recovery``: rebuilding from the data directory, repairing torn segments, quarantine;
- ``index``: in-memory sampling indexes (FIFO-bounded transitions, trials);
- ``samplers``: uniform episodes (trial, then start) and uniform transitions;
- ``rate_limiter``: Reverb-style min size and samples-per-insert;
- ``ingest``: paths (``.mcap`` databases, ``.snake`` logs, folders) to trials;
- ``metrics``: counters and rates for the status;
- ``client``: the calls other processes make; ``settings``: ``SEASNAKE_REPLAY_*``.
"""
