"""Race N threads on put-if-absent of the same keys; exactly one winner per key is required."""
import sys, threading, boto3, botocore
from botocore.config import Config
ep, bucket, prefix = sys.argv[1], sys.argv[2], sys.argv[3]
threads, keys = int(sys.argv[4]), int(sys.argv[5])
cfg = Config(max_pool_connections=threads * 2, retries={"max_attempts": 1})
def client():
    return boto3.client("s3", endpoint_url=ep, aws_access_key_id="test", aws_secret_access_key="testtest", region_name="us-east-1", config=cfg)
wins = [[] for _ in range(keys)]
errors = []
barrier = threading.Barrier(threads)
def run(t):
    c = client()
    for k in range(keys):
        if k == 0: barrier.wait()
        try:
            c.put_object(Bucket=bucket, Key=f"{prefix}/{k:020}.json", Body=f"writer {t}".encode(), IfNoneMatch="*")
            wins[k].append(t)
        except botocore.exceptions.ClientError as e:
            code = e.response["Error"]["Code"]
            if code not in ("PreconditionFailed", "ConditionalRequestConflict"):
                errors.append(code)
ts = [threading.Thread(target=run, args=(t,)) for t in range(threads)]
[t.start() for t in ts]; [t.join() for t in ts]
c = client()
bad = 0
for k in range(keys):
    try:
        body = c.get_object(Bucket=bucket, Key=f"{prefix}/{k:020}.json", ChecksumMode="DISABLED")["Body"].read().decode()
    except Exception as e:
        body = f"unreadable: {type(e).__name__}"
    if len(wins[k]) != 1 or body != f"writer {wins[k][0]}": bad += 1
print(f"{keys} keys x {threads} writers: keys with != 1 winner or wrong content: {bad}; winners per key: {sorted(set(len(w) for w in wins))}; other errors: {len(errors)} {sorted(set(errors))}")
