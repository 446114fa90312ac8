"""Real networks with fixed answers, standing in for trained ones where a test needs a known output."""

import torch

from trailnav import nets
from trailnav.deploy.weights import save_weights
from trailnav.perception.detect import VOC_CLASSES


def fixed_detector(path, person: bool):
    """A yolo-small file whose output is the same in every cell whatever the image (its head's weights zero,
    its biases the answer): with ``person``, a person 0.39 of the frame tall (above the pilot's 1/4-frame stop)
    in every cell; without, nothing above any threshold."""
    model = nets.build("yolo-small", seed=0).eval()
    with torch.no_grad():
        head = model.head
        head.weight.zero_()
        bias = torch.zeros_like(head.bias)
        bias[VOC_CLASSES.index("person")] = 10.0  # softmax: person ~1
        bias[20] = 5.0 if person else -8.0  # box 0's confidence (sigmoid)
        bias[21] = -8.0
        bias[22 + 2] = -0.5  # box 0: sqrt w = sigmoid(-0.5) = 0.38 -> w 0.14 of the image
        bias[22 + 3] = 0.5  # sqrt h = 0.62 -> h 0.39
        head.bias.copy_(bias)
    return save_weights(path, model, "yolo-small", provenance={"source": "test: a fixed answer"})


def frame_stats_module():
    """A module factory for ``control.isolated.ProcessWorker`` (built in its child process): each frame's sequence
    number, mean pixel and the state it came with, so a test sees what crossed the shared memory."""
    def compute(frame, state):
        return (frame.seq, float(frame.image.mean()), frame.image.shape, state)
    return compute
