#!/usr/bin/env python3
"""PyTorch reference for the training benchmark (docs/benchmarks.md, the `ghlog train` table):
the time of one real PyTorch training step of the paper's target network, so that the Rust
trainer can be compared with it side by side (`bench/train_bench.py` runs it next to
`ghlog train`).

The network is the authors' own model code, imported at run time from a checkout of
ShigemichiMatsuzaki/EdgeNets (MS2PL's fork of sacmehta/EdgeNets; nothing of it is copied here):
`ESPNetv2Segmentation` at scale s (default 2.0), 3 classes, the "city" decoder width (16), no
cosine classifier, with its auxiliary decoder on the 1/4-scale features, initialised from
scratch (the timing does not depend on the weights). Its forward returns the main ("out") and
auxiliary ("aux") logits already upsampled (bilinear, align_corners=True) to the input size; the
step uses them as they come. (The authors' forward also upsamples both branches' features to the
input size, "feat", which training does not need; that cost is part of their forward and so of
the figure.)

One step = forward, loss, backward, Adam step (lr 5e-4, eps 1e-8), model in train mode, on a
fixed batch (default 8 images of 3x256x480, normal noise; labels drawn from {0, 1, 2, 255}, seed
0). The loss is the paper's L_rect: per pixel `exp(-D_kl) * CE + D_kl`, with
`D_kl = sum_c p_c (log p_c - log q_c)`, p = softmax of the main logits, q = softmax of the
auxiliary logits, CE the main logits' cross entropy with the label; pixels labelled 255 take no
part in either term; the loss is the sum over labelled pixels divided by their number. Gradients
flow through both terms into both branches. `--no-aux` gives the second reference figure: plain
cross entropy of the main logits only (the model's forward still computes the auxiliary branch,
which then gets no gradient). The figure is the median of the timed steps, per image.

usage: torch_train_reference.py --edgenets DIR [--steps 6] [--warmup 2] [--batch 8]
           [--width 480] [--height 256] [--scale 2.0] [--threads T] [--no-aux]
           [--device cpu|cuda] [--amp [bf16|fp16]] [--json]

  PYTHONPATH=.torch .venv/bin/python bench/torch_train_reference.py --edgenets ../EdgeNets --json

DIR is the root of a checkout of ShigemichiMatsuzaki/EdgeNets (the folder holding `model/`,
`nn_layers/`, `utilities/`). Needs the `torch` package. `--threads` sets torch.set_num_threads
(default: all cores). On CUDA the clocks are read after torch.cuda.synchronize(); `--amp` runs
forward and loss under autocast (bf16 by default; fp16 with a GradScaler), the loss itself in
float32.
"""
import argparse
import json
import os
import statistics
import sys
import time


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--edgenets", required=True,
                    help="a checkout of ShigemichiMatsuzaki/EdgeNets (the folder holding model/)")
    ap.add_argument("--steps", type=int, default=6, help="timed steps")
    ap.add_argument("--warmup", type=int, default=2, help="untimed steps first")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=256)
    ap.add_argument("--scale", type=float, default=2.0, help="ESPNetv2 scale s")
    ap.add_argument("--classes", type=int, default=3)
    ap.add_argument("--lr", type=float, default=0.0005)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--no-aux", action="store_true",
                    help="plain cross entropy of the main branch instead of L_rect")
    ap.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    ap.add_argument("--amp", nargs="?", const="bf16", choices=["bf16", "fp16"], default=None,
                    help="CUDA autocast (bf16 by default; fp16 with a GradScaler)")
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    a = ap.parse_args()
    if a.steps < 1 or a.warmup < 0 or a.batch < 1 or a.threads < 1:
        ap.error("--steps and --batch and --threads must be >= 1, --warmup >= 0")
    if a.amp and a.device != "cuda":
        ap.error("--amp needs --device cuda")
    return a


def build_model(edgenets: str, scale: float, classes: int):
    root = os.path.abspath(edgenets)
    if not os.path.isfile(os.path.join(root, "model", "segmentation", "espnetv2.py")):
        raise SystemExit(f"{root}: not a checkout of ShigemichiMatsuzaki/EdgeNets "
                         "(no model/segmentation/espnetv2.py)")
    sys.path.insert(0, root)
    from model.segmentation.espnetv2 import ESPNetv2Segmentation

    class Args:  # the fields EESPNet and ESPNetv2Segmentation read
        s = scale
        channels = 3
        num_classes = 1000  # EESPNet's classifier size; the segmentation model deletes it
        dataset = "city"
        weights = ""
        use_cosine = False

    # aux_layer=2 (the constructor's default): the auxiliary decoder on the 1/4-scale features.
    return ESPNetv2Segmentation(Args(), classes=classes, dataset="city", aux_layer=2)


def main() -> None:
    a = parse_args()
    import torch
    import torch.nn.functional as F

    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    dev = torch.device(a.device)
    if a.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch.cuda.is_available() is False")

    model = build_model(a.edgenets, a.scale, a.classes).to(dev)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=a.lr, eps=1e-8)

    g = torch.Generator().manual_seed(0)
    x = torch.randn(a.batch, 3, a.height, a.width, generator=g).to(dev)
    values = torch.tensor([0, 1, 2, 255], dtype=torch.long)
    labels = values[torch.randint(0, 4, (a.batch, a.height, a.width), generator=g)].to(dev)
    mask = (labels != 255).unsqueeze(1)  # [N, 1, H, W]
    index = labels.masked_fill(labels == 255, 0).unsqueeze(1)
    maskf = mask.float()
    count = mask.sum().clamp(min=1).float()

    amp_dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(a.amp)
    scaler = torch.amp.GradScaler("cuda") if a.amp == "fp16" else None

    def sync():
        if a.device == "cuda":
            torch.cuda.synchronize()

    def loss_of(o):
        out = o["out"].float()
        if tuple(out.shape[2:]) != (a.height, a.width):
            out = F.interpolate(out, size=(a.height, a.width), mode="bilinear",
                                align_corners=True)
        lp = F.log_softmax(out, dim=1)
        ce = -lp.gather(1, index)
        if a.no_aux:
            per = ce
        else:
            aux = o["aux"].float()
            if tuple(aux.shape[2:]) != (a.height, a.width):
                aux = F.interpolate(aux, size=(a.height, a.width), mode="bilinear",
                                    align_corners=True)
            lq = F.log_softmax(aux, dim=1)
            kl = (lp.exp() * (lp - lq)).sum(dim=1, keepdim=True)
            per = torch.exp(-kl) * ce + kl
        return (per * maskf).sum() / count

    def step():
        opt.zero_grad(set_to_none=True)
        if amp_dtype is not None:
            with torch.autocast("cuda", dtype=amp_dtype):
                o = model(x)
                loss = loss_of(o)
        else:
            o = model(x)
            loss = loss_of(o)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.step(opt)
            scaler.update()
        else:
            loss.backward()
            opt.step()
        return loss

    for _ in range(a.warmup):
        step()
    sync()
    times = []
    loss = None
    for _ in range(a.steps):
        sync()
        t0 = time.perf_counter()
        loss = step()
        sync()
        times.append(time.perf_counter() - t0)
    last_loss = float(loss.detach())

    med = statistics.median(times)
    ms_per_image = 1000.0 * med / a.batch
    images_per_s = a.batch / med
    if a.json:
        print(json.dumps({
            "ms_per_image": round(ms_per_image, 3),
            "images_per_s": round(images_per_s, 4),
            "steps": a.steps,
            "batch": a.batch,
            "threads": a.threads,
            "device": a.device,
            "torch": torch.__version__,
            "loss": "ce" if a.no_aux else "rect",
            "amp": a.amp,
            "scale": a.scale,
            "width": a.width,
            "height": a.height,
            "step_seconds": [round(t, 4) for t in times],
            "last_loss": round(last_loss, 6),
        }))
        return
    what = "cross entropy, no aux" if a.no_aux else "L_rect with aux"
    amp = f" amp {a.amp}" if a.amp else ""
    print(f"pytorch {torch.__version__} {a.device}{amp} threads {a.threads}: "
          f"{ms_per_image:.1f} ms/image ({images_per_s:.2f} images/s) over {a.steps} steps of "
          f"batch {a.batch} at {a.width}x{a.height}, s={a.scale}, {what}")
    print("step seconds: " + " ".join(f"{t:.3f}" for t in times)
          + f" (median {med:.3f}; last loss {last_loss:.4f})")


if __name__ == "__main__":
    main()
