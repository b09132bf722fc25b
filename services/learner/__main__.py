"""``python -m services.learner``: run the learner service (see ``cli/learner.py``)."""

from cli.learner import standalone

if __name__ == "__main__":
    standalone()
