"""The tables of docs/results.md: a sweep's EVD means beside the published values (SPEC §10).

Run: ``python bench/results_tables.py docs/results/full/results.csv demos|spatial|distractors``
prints Markdown tables — per setting and split, one row per method, ours as mean ± s.e. (SPEC §2.6,
``deepirl.paper.reproduce.report.summarise``) with the published value in brackets where SPEC §10 has
one ([GP11] Fig. 1 and 2 for Objectworld, [DGP] Fig. 6 for Binaryworld); a setting with fewer than
8 finished runs says how many. Not part of the test suite.
"""
import csv
import math
import sys

from deepirl.paper.reproduce.report import summarise

def read_rows(path):
    rows = list(csv.DictReader(open(path)))
    for r in rows:
        r['evd'] = float(r['evd']); r['demos'] = int(r['demos']); r['colours'] = int(r['colours']) if r['colours'] else 0
    return rows


rows: list = []  # the sweep's table, read by main()
NS = [4, 8, 16, 32, 64, 128]; CS = [2, 4, 6, 8, 10, 12]
#: Published EVD by N: (env, features, split, method) -> values ([GP11] Fig. 1, [DGP] Fig. 6; SPEC §10).
P = {  # published: (env, features, split, method) -> values by N (or C for distractors)
 ('objectworld','discrete','training','gpirl'): [5.8,0.5,0.5,0.4,0.25,0.15],
 ('objectworld','discrete','training','maxent'): ['>30',25.7,14.8,12.3,10.2,8.6],
 ('objectworld','discrete','training','npbfirl'): [16.8,11.4,8.9,5.5,3.3,2.2],
 ('objectworld','discrete','transfer','gpirl'): [5.9,0.5,0.5,0.45,0.3,0.1],
 ('objectworld','discrete','transfer','maxent'): [28.8,25.9,19.3,15.5,12.9,11.6],
 ('objectworld','discrete','transfer','npbfirl'): [16.2,11.0,9.0,7.2,5.2,3.3],
 ('objectworld','continuous','training','gpirl'): [10.2,1.1,0.4,0.35,0.05,0.0],
 ('objectworld','continuous','training','maxent'): [19.5,14.7,16.2,14.8,13.3,12.2],
 ('objectworld','continuous','transfer','gpirl'): [10.4,1.3,0.5,0.35,0.05,0.05],
 ('objectworld','continuous','transfer','maxent'): [17.9,13.9,15.6,15.1,14.2,14.3],
 ('binaryworld','neighbourhood','training','gpirl'): [9.4,6,3,1.2,0.4,0.2],
 ('binaryworld','neighbourhood','training','maxent'): [21,22.8,23.1,23.3,23.6,23.6],
 ('binaryworld','neighbourhood','transfer','gpirl'): [23.2,21.7,19.3,17.2,16,15.2],
 ('binaryworld','neighbourhood','transfer','maxent'): [23.7,24.1,24.5,24.5,24.7,24.8],
}
#: Published EVD by colours C = 2 … 12 at N = 32: (features, split, method) -> values ([GP11] Fig. 2).
PD = {
 ('discrete','training','gpirl'): [0.4,0.5,0.6,0.6,0.7,1.3], ('discrete','training','maxent'): [12.3,14.6,15.7,19.6,17.2,16.5], ('discrete','training','npbfirl'): [5.5,6.0,6.4,5.0,4.3,5.3],
 ('discrete','transfer','gpirl'): [0.4,0.5,0.6,0.5,0.8,1.4], ('discrete','transfer','maxent'): [15.4,22.4,24.4,25.1,30,28], ('discrete','transfer','npbfirl'): [7.2,9.0,11.0,6.5,6.0,8.2],
 ('continuous','training','gpirl'): [0.4,0.5,0.5,0.5,0.7,1.2], ('continuous','training','maxent'): [14.7,13.5,15.7,16.1,14.6,18.5],
 ('continuous','transfer','gpirl'): [0.3,0.6,0.5,0.5,0.7,1.5], ('continuous','transfer','maxent'): [15.1,18.5,19.2,18.8,21.2,23.9],
}
LABEL = {'deepirl': 'DeepIRL', 'gpirl': 'GPIRL', 'maxent': 'MaxEnt', 'npbfirl': 'NPB-FIRL'}
def cell(rs, split):
    if not rs: return '–'
    s = summarise(rs)
    runs = s['runs']; m = s[f'{split}_mean']; se = s[f'{split}_se']
    txt = f"{m:.2f}" + ("" if math.isnan(se) else f" ± {se:.2f}")
    plural = '' if runs == 1 else 's'
    return txt + ('' if runs == 8 else f' ({runs} run{plural})')
def demos_table(env, kind, split):
    print(f"\n{env}, {kind}, **{split}** EVD — ours (published in brackets)\n")
    print("| method | " + " | ".join(f"N = {n}" for n in NS) + " |"); print("|---|" + "---|" * len(NS))
    for m in ('deepirl', 'gpirl', 'maxent', 'npbfirl'):
        rs_all = [r for r in rows if r['env'] == env and r['features'] == kind and r['method'] == m and r['model'] != 'conv' and r['colours'] in (0, 2)]
        if not rs_all and (env, kind, split, m) not in P: continue
        pub = P.get((env, kind, split, m))
        cells = []
        for i, n in enumerate(NS):
            c = cell([r for r in rs_all if r['demos'] == n], split)
            cells.append(c + (f" [{pub[i]}]" if pub else ""))
        print(f"| {LABEL[m]} | " + " | ".join(cells) + " |")
def spatial_table(env, designed, split):
    print(f"\n{env}, **{split}** EVD: ConvReward on raw inputs against MLPReward on designed features\n")
    print("| network | " + " | ".join(f"N = {n}" for n in NS) + " |"); print("|---|" + "---|" * len(NS))
    for label, kind, model in (("MLPReward, " + designed, designed, 'mlp'), ("ConvReward, raw", 'raw', 'conv')):
        rs_all = [r for r in rows if r['env'] == env and r['features'] == kind and r['method'] == 'deepirl' and r['model'] == model and r['colours'] in (0, 2)]
        print(f"| {label} | " + " | ".join(cell([r for r in rs_all if r['demos'] == n], split) for n in NS) + " |")
def distractor_table(kind, split):
    print(f"\nObjectworld, {kind}, N = 32, **{split}** EVD against colours C — ours ([GP11] Fig. 2 in brackets)\n")
    print("| method | " + " | ".join(f"C = {c}" for c in CS) + " |"); print("|---|" + "---|" * len(CS))
    for m in ('deepirl', 'gpirl', 'maxent', 'npbfirl'):
        rs_all = [r for r in rows if r['env'] == 'objectworld' and r['features'] == kind and r['method'] == m and r['model'] != 'conv' and r['demos'] == 32]
        pub = PD.get((kind, split, m))
        if not rs_all and not pub: continue
        print(f"| {LABEL[m]} | " + " | ".join(cell([r for r in rs_all if (r['colours'] or 2) == c], split) + (f" [{pub[i]}]" if pub else "") for i, c in enumerate(CS)) + " |")
def main():
    global rows
    rows[:] = read_rows(sys.argv[1])
    what = sys.argv[2]
    if what == 'demos':
        for env, kinds in (('objectworld', ('continuous', 'discrete')), ('binaryworld', ('neighbourhood',))):
            for kind in kinds:
                for split in ('training', 'transfer'):
                    demos_table(env, kind, split)
    elif what == 'spatial':
        for env, designed in (('objectworld', 'continuous'), ('binaryworld', 'neighbourhood')):
            for split in ('training', 'transfer'):
                spatial_table(env, designed, split)
    elif what == 'distractors':
        for kind in ('continuous', 'discrete'):
            for split in ('training', 'transfer'):
                distractor_table(kind, split)


if __name__ == "__main__":
    main()
