#!/usr/bin/env python3
"""How mutation fares in each run's second half: the share of offspring that beat their parent
(both scored in the same generation, on the same placements), the median offspring/parent
fitness ratio, and the share of genes an offspring differs from its parent in.
usage: offspring.py SWEEP_DIR [SWEEP_DIR...]"""
import glob, json, os, statistics as st, sys

for d in sys.argv[1:]:
    for s in sorted(glob.glob(d+'/seed-*')):
        H=[json.loads(l) for l in open(s+'/history.jsonl') if l.endswith('\n')]
        if len(H)<2: continue
        beat=[];ratio=[];changed=[]
        for h in H[len(H)//2:]:
            by_id={i['id']:i for i in h['individuals']}
            for i in h['individuals']:
                if i['origin'] in ('bitflip','small') and i['parent'] in by_id:
                    p=by_id[i['parent']]
                    beat.append(i['fitness']>p['fitness'])
                    if p['fitness']>0: ratio.append(i['fitness']/p['fitness'])
                    g1=bytes.fromhex(i['genes']); g0=bytes.fromhex(p['genes'])
                    changed.append(sum(a!=b for a,b in zip(g1,g0))/len(g1))
        if beat:
            print(f"{os.path.basename(d)}/{os.path.basename(s)} (gens {len(H)//2}-{len(H)-1}): offspring beating their parent {100*sum(beat)/len(beat):.0f} %, median offspring/parent fitness {st.median(ratio):.2f}, genes changed {100*st.mean(changed):.0f} %")
