"""Where the top of an ECO/FineGrasp ranking comes from, under ranking variants (a diagnostic).

    python benchmarks/top_ranking_variants.py CKPT DATA VIEWS K [raw|expected|trainbn|viewprob|graspness|expected_graspness]

Per view of the SimGraspNet folder DATA, the K best-scored decoded grasps are sorted into classes by their
labels (as ``checkpoint score``'s top-50 classes, with the unlabelled class tested first), printed as
counts and shares. ``raw``: ECO's raw-logit score sum (the official decode); ``expected``: the expected
score class under the softmax; ``trainbn``: BatchNorm on each view's own statistics (train mode);
``viewprob``: the expected score class times the view head's softmax probability of the decoded view (the
grasp's quality if its view is right, times how sure the view head is of that view); ``graspness``: the
graspness head's value at the seed alone; ``expected_graspness``: the expected score class times that
graspness (clipped at 0), so a seed the graspness head doubts sinks even if its grasp head is sure. Run it on views no
model trained on and that are not the benchmark's layouts (``dataset make`` with another seed) before
trusting a variant.
"""
import sys, numpy as np, torch
from grasp_bench.policies.neural.checkpoint import load_model
from grasp_bench.policies.neural.backbone import voxelize, torch_threads
from grasp_bench.simgraspnet.train import SimGraspNetDataset, _seed_labels, lattice_collision
from grasp_bench.simgraspnet.score import _decoded_cells
torch.set_num_threads(1)
ckpt, data, nviews, k = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
mode = sys.argv[5] if len(sys.argv) > 5 else "raw"
model = load_model(ckpt).eval()
if mode == "trainbn":
    model.train()
ds = SimGraspNetDataset(data)
rng = np.random.default_rng(0)
cats = {}
for index in np.linspace(0, len(ds) - 1, nviews).round().astype(int):
    s = ds.sample(int(index), 15000, "scene", rng)
    vox = voxelize(s["points"], 0.005)
    with torch_threads(1), torch.inference_mode():
        pred = model(torch.from_numpy(s["points"]), torch.ones(len(vox.indices), 3), vox)
    rows = model.decode(pred)
    views = model.template_views.double().numpy()
    vidx = np.argmax(pred.view_xyz.double().numpy() @ views.T, axis=1)
    seed = pred.seed_xyz.double().numpy()
    lab = lattice_collision(s, seed, vidx, _seed_labels(s, seed, vidx))
    a, d = _decoded_cells(model, pred)
    a, d = np.minimum(a, 11), np.minimum(d, 3)
    # seed on an object? nearest sampled point's objectness
    from scipy.spatial import cKDTree
    nn = cKDTree(s["points"]).query(seed)[1]
    on_obj = s["objectness"][nn] > 0
    if mode in ("expected", "viewprob", "expected_graspness"):
        p = torch.softmax(pred.head["score"].double(), dim=0).numpy()
        rows[:, 0] = (np.array([0, .2, .4, .6, .8, 1.0])[:, None] * p).sum(0)
    if mode in ("graspness", "expected_graspness"):
        graspness = np.clip(pred.seed_graspness.double().numpy(), 0.0, None)
        rows[:, 0] = graspness if mode == "graspness" else rows[:, 0] * graspness
    if mode == "viewprob":
        prob = torch.softmax(pred.view_scores.double(), dim=1).numpy()
        rows[:, 0] *= prob[np.arange(len(vidx)), vidx]
    top = np.argsort(-rows[:, 0], kind="stable")[:k]
    for i in top:
        if not lab["valid"][i]:
            c = "no label point (object)" if on_obj[i] else "no label point (table)"
        elif lab["view"][i].max() <= 0:
            c = "label point, no labelled view"
        elif lab["view"][i, vidx[i]] <= 0:
            c = "wrong view"
        elif lab["collision"][i, a[i], d[i]] and lab["mu"][i, a[i], d[i]] > 0:
            c = "collision cell"
        elif lab["mu"][i, a[i], d[i]] <= 0:
            c = "empty cell (no label grasp)" if not lab["collision"][i, a[i], d[i]] else "masked empty cell"
        else:
            c = "GOOD"
        cats[c] = cats.get(c, 0) + 1
tot = sum(cats.values())
for c, n in sorted(cats.items(), key=lambda x: -x[1]):
    print(f"{c:35s} {n:5d} {100*n/tot:5.1f}%")
