-- wrk script: POST the benchmark snapshot (four obstacles, two road edges, stored) to
-- /v1/snapshots/evaluate. Each request has its own session time so the session index grows
-- as in a real drive. Counts non-200 answers and prints them at the end.
wrk.method = "POST"
wrk.headers["Content-Type"] = "application/json"

local template = [[
{"session":"bench-%d","time":%d,"store":%s,"ego":{"position":{"x":0,"y":0},"yaw":0,"velocity":{"x":20,"y":0},
"acceleration":{"x":0,"y":0},"yaw_rate":0,"steering_angle":0.01},
"obstacles":[
{"id":"lead","position":{"x":30,"y":0},"yaw":0,"velocity":{"x":10,"y":0},"length":4.4,"width":1.7},
{"id":"left-lane","position":{"x":15,"y":3.5},"yaw":0,"velocity":{"x":18,"y":0},"length":4.4,"width":1.7},
{"id":"right-lane","position":{"x":5,"y":-3.5},"yaw":0,"velocity":{"x":22,"y":0},"length":4.4,"width":1.7},
{"id":"oncoming","position":{"x":120,"y":3.5},"yaw":3.14159,"velocity":{"x":-20,"y":0},"length":4.8,"width":1.9}],
"road_edges":[
{"id":"left-edge","points":[{"x":-50,"y":5.25},{"x":200,"y":5.25}],"side":"left"},
{"id":"right-edge","points":[{"x":-50,"y":-5.25},{"x":200,"y":-5.25}],"side":"right"}]}
]]

-- TDSTEER_BENCH_STORE=false measures the service without the database.
local store = os.getenv("TDSTEER_BENCH_STORE") == "false" and "false" or "true"
local counter = 0
local thread_id = 0
local threads = {}

function setup(thread)
  thread:set("id", thread_id)
  thread_id = thread_id + 1
  table.insert(threads, thread)
end

-- Optional argument (after `--`): milliseconds each connection waits between requests, for
-- a paced load of about connections * 1000 / delay requests/s.
function init(args)
  failures = 0
  pause = tonumber(args[1]) or 0
end

function delay()
  return pause
end

function request()
  counter = counter + 1
  return wrk.format(nil, nil, nil, string.format(template, id, counter, store))
end

function response(status, headers, body)
  if status ~= 200 then
    failures = failures + 1
  end
end

function done(summary, latency, requests)
  local failed = 0
  for _, t in ipairs(threads) do
    failed = failed + t:get("failures")
  end
  io.write(string.format("non-200 responses: %d\n", failed))
  for _, p in ipairs({50, 90, 99, 99.9}) do
    io.write(string.format("p%g latency: %.3f ms\n", p, latency:percentile(p) / 1000))
  end
end
