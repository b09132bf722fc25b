"""Experiments regenerated end to end through the service (``seasnake experiment NAME``).

Each experiment is a list of resumable stages (:mod:`.stages`) writing JSON and PNG files under
one output folder; the training stages run the real services as processes (:mod:`.training`).
"""
