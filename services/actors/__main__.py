"""``python -m seasnake.services.actors KIND [OPTIONS]``: the same commands as ``seasnake actor
KIND``."""

from seasnake.cli.actor import actor_app

if __name__ == "__main__":
    actor_app(prog_name="python -m seasnake.services.actors")
