"""xi, the filtered share of the advance and the deviation per episode, from the daemon's MCAP logs
(/control/step). Usage: python docs/session14/xi_stats.py 'DIR/carotid-perception-s7-ep*.mcap'"""
from mcap.reader import make_reader
import glob, json, sys, numpy as np
def steps(fn):
    out=[]
    with open(fn,'rb') as f:
        for sch,ch,msg in make_reader(f).iter_messages(topics=['/control/step']):
            d=json.loads(msg.data)
            if 'xi' in d: out.append(d)
    return out
for fn in sorted(glob.glob(sys.argv[1])):
    s=steps(fn)
    xi=np.array([x['xi'] for x in s if x['xi'] is not None])
    a=np.array([x['action'][0] for x in s if not x['held']]); fa=np.array([x['filtered_action'][0] for x in s if not x['held']])
    adv=a>0.1
    ra=np.mean(fa[adv]/a[adv]) if adv.any() else float('nan')
    print(fn[-9:-5], len(s), 'xi med %.2f p90 %.2f'%(np.median(xi),np.percentile(xi,90)), 'adv ratio %.2f'%ra, 'dev med %.1f'%np.median([x['deviation_mm'] for x in s]), 'mean adv %.2f'%np.mean([x['action'][0] for x in s]), 'mean |rot| %.2f'%np.mean([abs(x['action'][1]) for x in s]))
