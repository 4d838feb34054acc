"""PyTorch's side of `terrain bench-train`: the HAPTR2 training step of SPEC 4.1 (the authors'
`HAPTR_ModAtt`, the same layers, sizes and recipe as `haptr2.rs`), timed on this machine as the
reference the burn step is measured against. It is a benchmark script, never part of the product.

Protocol on stdin / stdout, one line each:
  argv               THREADS VARIANT MAL LENGTH CHANNELS CLASSES MODALITIES BATCH
                     (MAL 1 or 0; MODALITIES the channel ranges, "0-3,3-6")
  stdout             "ready TORCH_VERSION PARAMETERS" once the model is built and warmed up
  stdin  "N"         time N training steps (forward, class-weighted cross-entropy, backward,
                     AdamW), each on a fresh seeded batch of z-scored-like windows
  stdout             N nanosecond durations, space-separated
  stdin  "quit"
"""

import math
import sys
import time

try:
    import torch
    from torch import nn
except ImportError as error:  # the Rust side reports it and goes on without PyTorch
    print(f"unavailable {error}", flush=True)
    sys.exit(0)

WIDTH = 16
FEED_FORWARD = 128
DROPOUT = 0.1
LAYERS_AND_HEADS = {"light": (2, 4), "base": (4, 8), "large": (8, 8)}


class ModalityAttention(nn.Module):
    """Per modality a kernel-1 convolution to one series, BatchNorm, GELU, dropout; then one-head
    attention with every time step a query and every modality a key and a value."""

    def __init__(self, length, modalities):
        super().__init__()
        self.modalities = modalities
        m = len(modalities)
        self.squeeze = nn.ModuleList(nn.Conv1d(b - a, 1, 1) for a, b in modalities)
        self.norm = nn.ModuleList(nn.BatchNorm1d(1) for _ in modalities)
        self.dropout = nn.Dropout(DROPOUT)
        self.attention = nn.MultiheadAttention(m, 1, kdim=length, vdim=length, batch_first=True)

    def forward(self, x):  # x: [B, L, C]
        series = [
            self.dropout(nn.functional.gelu(norm(conv(x[:, :, a:b].transpose(1, 2)))))
            for (a, b), conv, norm in zip(self.modalities, self.squeeze, self.norm)
        ]
        series = torch.cat(series, 1)  # [B, M, L]
        attended, weights = self.attention(series.transpose(1, 2), series, series)
        return attended, weights


class Haptr2(nn.Module):
    def __init__(self, variant, mal, length, channels, classes, modalities):
        super().__init__()
        layers, heads = LAYERS_AND_HEADS[variant]
        self.mal = ModalityAttention(length, modalities) if mal else None
        attended = len(modalities) if mal else 0
        self.embedding = nn.Linear(channels + attended, WIDTH)
        self.embedding_norm = nn.LayerNorm(WIDTH)
        position = torch.arange(length).unsqueeze(1)
        frequency = torch.exp(torch.arange(0, WIDTH, 2) * (-math.log(10000.0) / WIDTH))
        table = torch.zeros(1, length, WIDTH)
        table[0, :, 0::2] = torch.sin(position * frequency)
        table[0, :, 1::2] = torch.cos(position * frequency)
        self.register_buffer("positions", table)
        layer = nn.TransformerEncoderLayer(
            WIDTH, heads, FEED_FORWARD, DROPOUT, activation="gelu", batch_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(WIDTH), enable_nested_tensor=False)
        self.head_norm = nn.BatchNorm1d(length)
        self.head_dropout = nn.Dropout(DROPOUT)
        self.classifier = nn.Linear(length, classes)

    def forward(self, x):
        if self.mal is not None:
            attended, _ = self.mal(x)
            x = torch.cat([x, attended], 2)
        encoded = self.embedding_norm(self.embedding(x)) + self.positions
        pooled = self.encoder(encoded).mean(2)
        return self.classifier(self.head_dropout(self.head_norm(pooled)))


def main() -> None:
    threads, variant, mal, length, channels, classes, modalities, batch = sys.argv[1:9]
    threads, length, channels, classes, batch = map(int, (threads, length, channels, classes, batch))
    modalities = [tuple(int(v) for v in r.split("-")) for r in modalities.split(",")]
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = Haptr2(variant, mal == "1", length, channels, classes, modalities)
    model.train()
    parameters = sum(p.numel() for p in model.parameters() if p.requires_grad)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-3)
    loss_fn = nn.CrossEntropyLoss(weight=torch.ones(classes))
    generator = torch.Generator().manual_seed(0)

    def step():
        x = torch.randn(batch, length, channels, generator=generator)
        y = torch.randint(0, classes, (batch,), generator=generator)
        optimizer.zero_grad(set_to_none=True)
        loss = loss_fn(model(x), y)
        loss.backward()
        optimizer.step()

    for _ in range(3):
        step()
    print(f"ready {torch.__version__} {parameters}", flush=True)
    for line in sys.stdin:
        command = line.split()
        if not command or command[0] == "quit":
            break
        times = []
        for _ in range(int(command[0])):
            started = time.perf_counter_ns()
            step()
            times.append(time.perf_counter_ns() - started)
        print(" ".join(map(str, times)), flush=True)


if __name__ == "__main__":
    main()
