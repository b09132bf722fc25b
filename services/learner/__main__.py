"""``python -m seasnake.services.learner``: run the learner service (see ``cli/learner.py``)."""

from seasnake.cli.learner import standalone

if __name__ == "__main__":
    standalone()
