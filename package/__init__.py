"""seasnake: distributed actor/learner training of decentralized snake-robot locomotion.

This folder (``package/``) is the ``seasnake`` package itself; its subpackages are the
repository's top-level folders ``common/``, ``services/``, ``cli/`` and ``deploy/``, which
``setup.py`` installs as ``seasnake.common``, ``seasnake.services``, ``seasnake.cli`` and
``seasnake.deploy``.

Importing seasnake, which importing any ``seasnake.*`` module does first, registers the
``seasnake/*`` gymnasium ids (:mod:`seasnake.common.gym_registration`, cheap: gymnasium is not
imported here). A non-editable install also imports this package at interpreter start
(``seasnake-gymnasium.pth``), so ``gymnasium.make("seasnake/SnakeWindows-v0")`` works there with
no project import at all.
"""

from __future__ import annotations

from seasnake.common.gym_registration import install_hook

install_hook()
