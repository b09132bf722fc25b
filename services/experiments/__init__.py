"""Published experiments regenerated through the service, one module each
(``seasnake experiment NAME``).

The paper experiment (:mod:`.paper`) is a list of resumable stages (:mod:`.stages`) writing JSON
and PNG files under one output folder; its training stage runs the real services as processes
(:mod:`.training`).
"""
