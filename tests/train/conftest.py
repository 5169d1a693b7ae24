"""Keep torch to one thread: the test machine is shared and small."""

import torch

torch.set_num_threads(1)
