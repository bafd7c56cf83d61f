"""An agent that takes its time (50 ms a step): a run of it is still going when a test kills it."""

import time

import numpy as np

from mtsafe_bench.eval.agent import Agent


class SlowAgent(Agent):
    """Drives straight on, slowly."""

    def reset(self, contexts):
        self.slots = len(contexts)

    def act(self, observations):
        time.sleep(0.05)
        return np.zeros((len(observations), 2), dtype=np.float32)

    def save(self, path):
        path.write_text("slow")

    @classmethod
    def load(cls, path):
        return cls()
