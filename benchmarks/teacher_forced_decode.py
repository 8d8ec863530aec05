"""Teacher-forced decode: labels written into GSNet's output format, decoded by GSNet.decode, placed in the
world as the policy places them, against the same label grasps placed natively (no network involved).

    python benchmarks/teacher_forced_decode.py DATA N_VIEWS

DATA is a `grasp-bench dataset make` folder; N_VIEWS views evenly spread over it. Per view, for random
object points that have a labelled view: the rotation (jaw-symmetric) and centre difference between each
decoded grasp and its label grasp, and the share of each that the execution masks reject, tested against
the view's observed cloud and against the objects' label surface points. The gap between "decoded" and
"native" on the label surface is what the network output lattice costs (simgraspnet/lattice.py).
"""
import sys, numpy as np, torch
torch.set_num_threads(1)
from scipy.spatial import cKDTree
from grasp_bench.grasp import GraspSet
from grasp_bench.pointcloud import transform_points
from grasp_bench.policies.neural.models import GSNet, SeedPrediction
from grasp_bench.simgraspnet.train import SimGraspNetDataset, _seed_labels, view_matching
from grasp_bench.simgraspnet.scenes import ExecutionModel, grasp_collision
from grasp_bench.simgraspnet.labels import DEPTHS_M, grasp_rotations
m = GSNet(); ROT = grasp_rotations()
if len(sys.argv) != 3:
    sys.exit("usage: python benchmarks/teacher_forced_decode.py DATA N_VIEWS")
ds = SimGraspNetDataset(sys.argv[1]); rng = np.random.default_rng(0)
EM = ExecutionModel()
def coll_at(world_t, world_R, widths, depths, pts):
    c = grasp_collision(world_t, world_R, widths, pts, EM)
    dbin = np.abs(np.asarray(DEPTHS_M)[None, :] - depths[:, None]).argmin(axis=1)
    return c[np.arange(len(world_t)), dbin]
for index in np.linspace(0, len(ds) - 1, int(sys.argv[2])).round().astype(int):
    s = ds.sample(int(index), 15000, "scene", rng); sc = s["scene"]
    T_wc = s["T_world_camera"]; T_cw = np.linalg.inv(T_wc)
    obj = np.flatnonzero(s["objectness"] > 0)
    seeds = s["points"][rng.choice(obj, min(1024, len(obj)), replace=False)].astype(np.float64)
    lab0 = _seed_labels(s, seeds, np.zeros(len(seeds), int))
    keep = lab0["valid"] & (lab0["view"].max(1) > 0)
    seeds = seeds[keep]; best = lab0["view"][keep].argmax(1)
    lab = _seed_labels(s, seeds, best)
    good = (lab["mu"] > 0) & ~lab["collision"] & (lab["width"] <= 0.1)
    score = np.where(good, 1.1 - lab["mu"], 0.0)
    has = good.any(axis=(1, 2))
    seeds, best, score, width = seeds[has], best[has], score[has], lab["width"][has]
    pred = SeedPrediction(seed_xyz=torch.from_numpy(seeds).float(), view_xyz=m.template_views[torch.from_numpy(best)],
                          head={"score": torch.from_numpy(score).float().permute(1, 2, 0),
                                "width": torch.from_numpy(width * 10 / 1.2).float().permute(1, 2, 0)}, num_graspable=len(seeds))
    rows = m.decode(pred); world = GraspSet(rows).transformed(T_wc)
    cell = score.reshape(len(score), -1).argmax(1); ka, kd = cell // 4, cell % 4
    # the same label grasp, natively: object label point, object-frame rotation
    cam_pts, owner, local, mats = [], [], [], []
    for i, (o, T_wo) in enumerate(zip(sc.objects, sc.poses)):
        T_co = T_cw @ T_wo
        cam_pts.append(transform_points(T_co, o["labels"].points.astype(np.float64)))
        owner.append(np.full(len(o["labels"].points), i)); local.append(np.arange(len(o["labels"].points)))
        mats.append(view_matching(T_co[:3, :3]))
    cam_pts, owner, local = map(np.concatenate, (cam_pts, owner, local))
    _, nn = cKDTree(cam_pts).query(seeds)
    nat_t, nat_R = np.zeros((len(seeds), 3)), np.zeros((len(seeds), 3, 3))
    for j in range(len(seeds)):
        i, p = owner[nn[j]], local[nn[j]]
        perm, shift = mats[i]
        v = perm[best[j]]; a = (ka[j] - shift[best[j]]) % 12
        T_wo = sc.poses[i]
        nat_t[j] = transform_points(T_wo, sc.objects[i]["labels"].points[p:p + 1].astype(np.float64))[0]
        nat_R[j] = T_wo[:3, :3] @ ROT[v, a]
    dR = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", nat_R, world.rotations) - 1) / 2, -1, 1)))
    # jaws symmetric: flip about approach
    flip = world.rotations @ np.diag([1, -1, -1])
    dR2 = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", nat_R, flip) - 1) / 2, -1, 1)))
    dRm = np.minimum(dR, dR2)
    dt = np.linalg.norm(nat_t - world.translations, axis=1)
    depths_nat = np.asarray(DEPTHS_M)[kd]
    pts_cloud = transform_points(T_wc, s["points"].astype(np.float64)); pts_cloud = pts_cloud[pts_cloud[:, 2] > 0.002]
    surf = np.concatenate([transform_points(T_wo, o["labels"].points.astype(np.float64)) for o, T_wo in zip(sc.objects, sc.poses)])
    c_dec_cloud = coll_at(world.translations, world.rotations, world.widths, world.depths, pts_cloud)
    c_nat_cloud = coll_at(nat_t, nat_R, width[np.arange(len(seeds)), ka, kd], depths_nat, pts_cloud)
    c_nat_surf = coll_at(nat_t, nat_R, width[np.arange(len(seeds)), ka, kd], depths_nat, surf)
    c_dec_surf = coll_at(world.translations, world.rotations, world.widths, world.depths, surf)
    print(f"view {index}: n {len(seeds)} rot diff deg p50/p90 {np.percentile(dRm,[50,90]).round(1)} centre diff mm p50/p90 {np.percentile(dt*1000,[50,90]).round(1)} depth diff {np.abs(depths_nat-world.depths).max():.3f}")
    print(f"    collision: decoded+cloud {c_dec_cloud.mean():.2f} native+cloud {c_nat_cloud.mean():.2f} decoded+labelsurf {c_dec_surf.mean():.2f} native+labelsurf {c_nat_surf.mean():.2f}")
