openapi: 3.1.0
info:
  title: WiKaF positioning service
  version: 1.0.0
  description: |
    Map-free pedestrian positioning: sessions of raw sensor epochs in, estimates out.
    Keys come in the `Authorization: Bearer <key>` header only (never in URLs). Roles: device keys
    reach their own user's sessions, operator keys read the sessions of their organisation, admin
    keys do everything in every organisation (keys, deletion, erasure). Every key, building and
    session belongs to one organisation (`org`, "default" unless given); another organisation's
    session or building is answered 404, as one that does not exist, so that ids leak nothing.
    Errors are RFC 9457 problem details (application/problem+json) with a stable `code`. The
    WebSocket stream (same port, keys and sessions) is described in schema/asyncapi.yaml.
  license:
    name: Proprietary; all rights reserved
    identifier: LicenseRef-WiKaF-Proprietary
servers:
  - url: http://127.0.0.1:8080
security:
  - bearer: []
paths:
  /livez:
    get:
      operationId: getLiveness
      summary: The process is alive
      security: []
      responses:
        "200": {description: alive, content: {application/json: {schema: {$ref: "#/components/schemas/Status"}}}}
        "400": {$ref: "#/components/responses/Problem"}
  /readyz:
    get:
      operationId: getReadiness
      summary: Ready to serve (database reachable, a cluster node's liveness held, prefilter loaded; rules.status fallback when the activated rule base failed its check at start)
      security: []
      responses:
        "200": {description: ready, content: {application/json: {schema: {$ref: "#/components/schemas/Readiness"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "503": {description: not ready, content: {application/json: {schema: {$ref: "#/components/schemas/Readiness"}}}}
  /metrics:
    get:
      operationId: getMetrics
      summary: Prometheus metrics (text format 0.0.4; no per-user labels); operator or admin keys (no key on --metrics-listen)
      responses:
        "200": {description: metrics, content: {text/plain: {schema: {type: string}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/sessions:
    post:
      operationId: openSession
      summary: Open a session (device keys for their own user; admins for any user)
      requestBody:
        required: true
        content: {application/json: {schema: {$ref: "#/components/schemas/SessionSetup"}}}
      responses:
        "201":
          description: opened
          headers: {Location: {schema: {type: string}}}
          content: {application/json: {schema: {$ref: "#/components/schemas/Session"}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
    get:
      operationId: listSessions
      summary: List sessions (operators, admins)
      parameters:
        - {name: user, in: query, schema: {type: string}}
        - {name: org, in: query, schema: {type: string}, description: "admins: one organisation's sessions (operators always list their own organisation's)"}
        - {name: state, in: query, schema: {type: string, enum: [open, closed]}}
        - {name: limit, in: query, schema: {type: integer, minimum: 1, maximum: 1000, default: 100}}
        - {name: cursor, in: query, schema: {type: string}, description: next_cursor of the previous page}
      responses:
        "200": {description: a page, content: {application/json: {schema: {$ref: "#/components/schemas/SessionList"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/sessions/{id}:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}}
    get:
      operationId: getSession
      summary: A session (its owner, operators, admins)
      responses:
        "200": {description: the session, content: {application/json: {schema: {$ref: "#/components/schemas/Session"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
    delete:
      operationId: closeSession
      summary: Close a session (its owner, admins); its track stays
      responses:
        "200": {description: closed, content: {application/json: {schema: {$ref: "#/components/schemas/Session"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "409": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/data:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}}
    delete:
      operationId: deleteSessionData
      summary: Delete a session and all its stored epochs and estimates (admins)
      responses:
        "204": {description: deleted}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/sessions/{id}/epochs:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}}
    post:
      operationId: submitEpochs
      summary: Submit a batch of epochs; one estimate per epoch, answered after the commit
      description: |
        The batch is validated as a whole before anything is processed. Every epoch carries a
        `seq` (400 without). An epoch whose `seq` is already stored with the same content is
        answered again from storage, not processed twice; with other content the batch is refused
        (409 seq_reused, the detail names the epoch's index and seq, nothing is stored). A new
        epoch older than the session's last one is refused (409 time_backwards); so is a new `seq`
        that does not increase (409 seq_out_of_order). A member unknown at any level (e.g.
        `gnss[0].accuracy`) is refused with 400 and its path. In a cluster, a session that is
        moving between nodes is answered 503 session_moving with Retry-After: resend the same
        epochs (same `seq`) then; nothing of the batch was stored.
      parameters:
        - {name: explain, in: query, schema: {type: boolean, default: false}, description: add the prefilter's explanation}
      requestBody:
        required: true
        content:
          application/json: {schema: {type: array, minItems: 1, maxItems: 10000, items: {$ref: "#/components/schemas/Epoch"}}}
          application/x-ndjson: {schema: {type: string, description: one Epoch object per line}}
      responses:
        "200": {description: estimates, content: {application/json: {schema: {$ref: "#/components/schemas/EstimateBatch"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "409": {$ref: "#/components/responses/Problem"}
        "413": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/track:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}}
    get:
      operationId: getTrack
      summary: The session's estimates by time range, paged; or exported
      parameters:
        - {name: from, in: query, schema: {type: number}, description: first t_s (inclusive)}
        - {name: to, in: query, schema: {type: number}, description: last t_s (inclusive)}
        - {name: limit, in: query, schema: {type: integer, minimum: 1, maximum: 10000, default: 1000}}
        - {name: cursor, in: query, schema: {type: string}}
        - {name: explain, in: query, schema: {type: boolean, default: false}}
        - {name: format, in: query, schema: {type: string, enum: [json, geojson, gpx, csv], default: json}}
        - {name: smoothed, in: query, schema: {type: boolean, default: false}, description: "the RTS-smoothed track, recomputed from the stored epochs (flag SMOOTHED on each item)"}
        - {name: raw, in: query, schema: {type: boolean, default: false}, description: "format json only: each item also carries the stored input epoch as `epoch` (the raw GNSS fixes, compass, pressure and step readings, as received), for the dashboard's raw-beside-filtered view"}
      responses:
        "200":
          description: a page (json) or the whole range (exports)
          content:
            application/json: {schema: {$ref: "#/components/schemas/TrackPage"}}
            application/geo+json:
              schema:
                type: object
                description: "RFC 7946 FeatureCollection: Points [lon, lat] with t_s, time, sigma_m, mode, floor in properties, and a LineString"
                required: [type, features]
                properties:
                  type: {const: FeatureCollection}
                  features:
                    type: array
                    items:
                      type: object
                      required: [type, geometry, properties]
                      properties:
                        type: {const: Feature}
                        geometry:
                          type: object
                          required: [type, coordinates]
                          properties:
                            type: {enum: [Point, LineString]}
                            coordinates: {type: array}
                        properties: {type: object}
            application/gpx+xml: {schema: {type: string, description: "GPX 1.1: <time> on every point when the session has t0_unix_s; no <ele> (heights are relative); relative height, floor, t_s, sigma_m in <extensions> of namespace https://wikaf.example/gpx/1"}}
            text/csv: {schema: {type: string, description: "columns seq,t_s,time,lat_deg,lon_deg,sigma_m,heading_deg,speed_mps,height_m,floor,mode,flags (time: ISO 8601 UTC, empty without t0_unix_s); the same columns as wikaf replay's estimates file"}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
        "500": {$ref: "#/components/responses/Problem"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/keys:
    post:
      operationId: createKey
      summary: Create a key (admins); the key is shown in this answer only
      requestBody:
        required: true
        content: {application/json: {schema: {$ref: "#/components/schemas/KeyRequest"}}}
      responses:
        "201": {description: created, content: {application/json: {schema: {$ref: "#/components/schemas/Key"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
    get:
      operationId: listKeys
      summary: List keys (admins; never the keys themselves)
      responses:
        "200": {description: keys, content: {application/json: {schema: {$ref: "#/components/schemas/KeyList"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/keys/{id}:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}}
    delete:
      operationId: revokeKey
      summary: Revoke a key (admins)
      responses:
        "204": {description: revoked}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "409": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/users/{user}:
    parameters:
      - {name: user, in: path, required: true, schema: {type: string, minLength: 1, maxLength: 128}}
    delete:
      operationId: eraseUser
      summary: Erase everything of one user (admins)
      description: |
        Deletes every session of the user with its epochs and estimates, and every key of the user
        (deleted, not revoked). Open sessions are dropped from memory first; WebSocket subscribers
        are told ({"type":"ended","reason":"erased"}). 404 when nothing of the user is stored; 409
        for the calling key's own user.
      responses:
        "200": {description: erased, content: {application/json: {schema: {$ref: "#/components/schemas/Erasure"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "409": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/pairing-codes:
    post:
      operationId: createPairingCode
      summary: Create a pairing code for a phone (operators, admins); the code is shown in this answer only
      description: |
        A short-lived (pairing_code_ttl_s, default 600 s), single-use code that the phone page
        (/phone/) exchanges for a device key of the given user (POST /v1/pairing-codes/claim). Only
        its SHA-256 is stored. An operator pairs phones of new users only (409 user_exists for a user
        that has keys or sessions, and its code is void once the user has them); an admin pairs
        anyone.
      requestBody:
        required: true
        content: {application/json: {schema: {$ref: "#/components/schemas/PairingCodeRequest"}}}
      responses:
        "201": {description: created, content: {application/json: {schema: {$ref: "#/components/schemas/PairingCode"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "409": {$ref: "#/components/responses/Problem"}
        "413": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
        "503": {$ref: "#/components/responses/Problem"}
  /v1/pairing-codes/claim:
    post:
      operationId: claimPairingCode
      summary: Exchange a pairing code for a device key (no key needed); the key is shown in this answer only
      description: |
        Succeeds once per code, before it expires, also under concurrent claims. An unknown,
        expired or used code is 401 invalid_pairing_code and counts as a failed authentication of
        the address: after auth_failure_burst of them the address is answered 429 too_many_failures
        before any code is looked up.
      security: []
      requestBody:
        required: true
        content: {application/json: {schema: {$ref: "#/components/schemas/PairingClaim"}}}
      responses:
        "201": {description: the device key, content: {application/json: {schema: {$ref: "#/components/schemas/Key"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "413": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
        "503": {$ref: "#/components/responses/Problem"}
  /v1/buildings:
    post:
      operationId: createBuilding
      summary: Create a building with its levels (admins)
      requestBody:
        required: true
        content: {application/json: {schema: {$ref: "#/components/schemas/BuildingRequest"}}}
      responses:
        "201":
          description: created
          headers: {Location: {schema: {type: string}}}
          content: {application/json: {schema: {$ref: "#/components/schemas/Building"}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
    get:
      operationId: listBuildings
      summary: List buildings (every key; an app finds the building_id to open a session with)
      responses:
        "200": {description: buildings, content: {application/json: {schema: {$ref: "#/components/schemas/BuildingList"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/buildings/{id}:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}}
    get:
      operationId: getBuilding
      summary: A building with its levels and its active characteristic (every key)
      responses:
        "200": {description: the building, content: {application/json: {schema: {$ref: "#/components/schemas/Building"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/buildings/{id}/calibrations:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}}
    post:
      operationId: uploadCalibration
      summary: Upload a calibration campaign (admins); the fitted characteristic becomes active
      description: |
        Readings on known levels (by ordinal) or heights. The building characteristic is fitted by
        least squares (linear, parabolic, hyperbolic; each term t-tested). On success the campaign
        and the characteristic are stored and the characteristic becomes the building's active one.
        When the data cannot support a fit the answer is 422 with the fit's code (one_level_only,
        too_few_readings, non_monotonic, invalid_reading, slope_not_significant, singular), nothing
        is stored and the previous characteristic stays active.
      requestBody:
        required: true
        content: {application/json: {schema: {$ref: "#/components/schemas/CalibrationRequest"}}}
      responses:
        "201": {description: fitted and active, content: {application/json: {schema: {$ref: "#/components/schemas/Characteristic"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/buildings/{id}/characteristics:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}}
    get:
      operationId: listCharacteristics
      summary: The building's characteristics, newest first, with the active one marked (every key)
      responses:
        "200": {description: history, content: {application/json: {schema: {$ref: "#/components/schemas/CharacteristicList"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/rules:
    get:
      operationId: getRules
      summary: The active rule base (version, files, activation), firing counts per rule since start, and the activation history (operators, admins)
      responses:
        "200": {description: status, content: {application/json: {schema: {$ref: "#/components/schemas/RuleStatus"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
    post:
      operationId: uploadRules
      summary: Uploads a rule base, checks it (load, scenario tests, every file tested) and activates it only if the check passed; sessions switch at their next epoch (admins)
      requestBody:
        required: true
        content: {application/json: {schema: {$ref: "#/components/schemas/RuleUpload"}}}
      responses:
        "201": {description: activated, headers: {Location: {schema: {type: string}}}, content: {application/json: {schema: {$ref: "#/components/schemas/RuleCandidate"}}}}
        "200": {description: the same version is active already (unchanged), content: {application/json: {schema: {$ref: "#/components/schemas/RuleCandidate"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "409": {$ref: "#/components/responses/Problem"}
        "413": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/rules/check:
    post:
      operationId: checkRules
      summary: Checks a candidate rule base without activating it; the report says whether it would be accepted (admins)
      requestBody:
        required: true
        content: {application/json: {schema: {$ref: "#/components/schemas/RuleUpload"}}}
      responses:
        "200": {description: the check report (status checked or failed_check), content: {application/json: {schema: {$ref: "#/components/schemas/RuleCandidate"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "409": {$ref: "#/components/responses/Problem"}
        "413": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
  /v1/rules/versions/{version}:
    parameters:
      - {name: version, in: path, required: true, schema: {type: string}}
    get:
      operationId: getRuleVersion
      summary: One rule base this service has run, with its files and tests (operators, admins)
      responses:
        "200": {description: the rule base, content: {application/json: {schema: {$ref: "#/components/schemas/RuleBase"}}}}
        "400": {$ref: "#/components/responses/Problem"}
        "401": {$ref: "#/components/responses/Problem"}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "429": {$ref: "#/components/responses/RateLimited"}
components:
  securitySchemes:
    bearer: {type: http, scheme: bearer, description: "wk_<12 hex id>_<64 hex>; keys issued before ids: wk_<64 hex>"}
  responses:
    Problem:
      description: RFC 9457 problem details
      content: {application/problem+json: {schema: {$ref: "#/components/schemas/Problem"}}}
    Unavailable:
      description: "try again later: storage_unavailable, overloaded (the service's request queue is full), session_moving (a cluster: another node serves the session, or it is moving between nodes; with Retry-After), or busy (a smoothed track: as many are being computed as the service computes at once; with Retry-After)"
      headers: {Retry-After: {schema: {type: integer}, description: seconds, required: false}}
      content: {application/problem+json: {schema: {$ref: "#/components/schemas/Problem"}}}
    RateLimited:
      description: "too many requests for this key (rate_limited: reads cost by the epochs they read, a smoothed track 1 token per 10 epochs), or too many failed authentications from this address (too_many_failures)"
      headers: {Retry-After: {schema: {type: integer}, description: seconds}}
      content: {application/problem+json: {schema: {$ref: "#/components/schemas/Problem"}}}
  schemas:
    Status: {$ref: "messages.schema.json#/$defs/Status"}
    Readiness: {$ref: "messages.schema.json#/$defs/Readiness"}
    Problem: {$ref: "messages.schema.json#/$defs/Problem"}
    GeoPoint: {$ref: "messages.schema.json#/$defs/GeoPoint"}
    Anchor: {$ref: "messages.schema.json#/$defs/Anchor"}
    SessionSetup: {$ref: "messages.schema.json#/$defs/SessionSetup"}
    Session: {$ref: "messages.schema.json#/$defs/Session"}
    SessionList: {$ref: "messages.schema.json#/$defs/SessionList"}
    Epoch: {$ref: "messages.schema.json#/$defs/Epoch"}
    Estimate: {$ref: "messages.schema.json#/$defs/Estimate"}
    EstimateBatch: {$ref: "messages.schema.json#/$defs/EstimateBatch"}
    TrackPage: {$ref: "messages.schema.json#/$defs/TrackPage"}
    KeyRequest: {$ref: "messages.schema.json#/$defs/KeyRequest"}
    Key: {$ref: "messages.schema.json#/$defs/Key"}
    KeyList: {$ref: "messages.schema.json#/$defs/KeyList"}
    Erasure: {$ref: "messages.schema.json#/$defs/Erasure"}
    Org: {$ref: "messages.schema.json#/$defs/Org"}
    PairingCodeRequest: {$ref: "messages.schema.json#/$defs/PairingCodeRequest"}
    PairingCode: {$ref: "messages.schema.json#/$defs/PairingCode"}
    PairingClaim: {$ref: "messages.schema.json#/$defs/PairingClaim"}
    Level: {$ref: "messages.schema.json#/$defs/Level"}
    BuildingRequest: {$ref: "messages.schema.json#/$defs/BuildingRequest"}
    Building: {$ref: "messages.schema.json#/$defs/Building"}
    BuildingList: {$ref: "messages.schema.json#/$defs/BuildingList"}
    CalibrationReading: {$ref: "messages.schema.json#/$defs/CalibrationReading"}
    CalibrationRequest: {$ref: "messages.schema.json#/$defs/CalibrationRequest"}
    Characteristic: {$ref: "messages.schema.json#/$defs/Characteristic"}
    CharacteristicList: {$ref: "messages.schema.json#/$defs/CharacteristicList"}
    NamedText: {$ref: "messages.schema.json#/$defs/NamedText"}
    RuleUpload: {$ref: "messages.schema.json#/$defs/RuleUpload"}
    RuleCheckReport: {$ref: "messages.schema.json#/$defs/RuleCheckReport"}
    RuleActivation: {$ref: "messages.schema.json#/$defs/RuleActivation"}
    RuleCandidate: {$ref: "messages.schema.json#/$defs/RuleCandidate"}
    RuleStatus: {$ref: "messages.schema.json#/$defs/RuleStatus"}
    RuleBase: {$ref: "messages.schema.json#/$defs/RuleBase"}
