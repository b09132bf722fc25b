"""``python -m services.actors KIND [OPTIONS]``: the same commands as ``seasnake actor KIND``."""

from cli.actor import actor_app

if __name__ == "__main__":
    actor_app(prog_name="python -m services.actors")
