openapi: 3.1.0
info:
  title: hexd
  description: 'Behavior server for a RHex-class hexapod: status, commands, live telemetry, parameters and metrics. Every error is `{"error": "<code>", "message": "<text>"}`; unknown routes answer 404 and wrong methods 405 in the same shape.'
  license:
    name: ''
  version: 0.1.0
paths:
  /api/v1/status:
    get:
      tags:
      - status
      summary: 'Current status: behavior, state, power, legs, attitude, links, loop and CAN counters.'
      operationId: status
      responses:
        '200':
          description: The latest snapshot
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Snapshot'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/behavior:
    put:
      tags:
      - commands
      summary: Switch behavior through the supervisor's transition table.
      operationId: set_behavior
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/BehaviorRequest'
        required: true
      responses:
        '200':
          description: Accepted; the snapshot after the change
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Snapshot'
        '400':
          description: Malformed JSON or wrong content type
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: Refused by the supervisor in the current state
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          description: Body larger than http.max_body_bytes
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: Unknown behavior name or invalid body
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Control loop unavailable or request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/arm:
    put:
      tags:
      - commands
      summary: Arm (axes to closed loop) or disarm (axes idle).
      operationId: set_arm
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/ArmRequest'
        required: true
      responses:
        '200':
          description: Accepted; the snapshot after the change
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Snapshot'
        '400':
          description: Malformed JSON or wrong content type
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: Refused by the supervisor in the current state
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          description: Body larger than http.max_body_bytes
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: Invalid body
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Control loop unavailable or request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/walk:
    put:
      tags:
      - commands
      summary: 'Set the walk command: speed and turn, each −1..1.'
      description: |-
        Accepted in every state (standing, sitting, disarmed): the walk behaviors follow it from the
        moment one runs; while none runs it moves nothing.
      operationId: set_walk
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/WalkRequest'
        required: true
      responses:
        '200':
          description: Accepted; the snapshot after the change
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Snapshot'
        '400':
          description: Malformed JSON or wrong content type
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          description: Body larger than http.max_body_bytes
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: Speed or turn outside −1..1, or invalid body
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Control loop unavailable or request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/pause:
    post:
      tags:
      - commands
      summary: 'Pause-and-stand: while walking, reactive stand in place.'
      operationId: pause
      responses:
        '200':
          description: Accepted; the snapshot after the change
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Snapshot'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: Refused by the supervisor in the current state
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Control loop unavailable or request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/resume:
    post:
      tags:
      - commands
      summary: Resume the walk behavior that was paused.
      operationId: resume
      responses:
        '200':
          description: Accepted; the snapshot after the change
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Snapshot'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: Refused by the supervisor in the current state
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Control loop unavailable or request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/calibrate:
    post:
      tags:
      - commands
      summary: |-
        Leg calibration: every leg is held at `angle_rad` (a jig, or by hand); each drive's
        encoder is set to read that (CANSimple Set_Absolute_Position). Only while disarmed with all
        six axes online; arming is refused for 0.1 s afterwards while the drives take it.
      operationId: calibrate
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/CalibrateRequest'
        required: true
      responses:
        '200':
          description: Accepted; the snapshot after the change
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Snapshot'
        '400':
          description: Malformed JSON or wrong content type
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: 'Refused: armed, starting, or an axis offline'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          description: Body larger than http.max_body_bytes
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: Angle not finite or beyond ±π, or invalid body
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Control loop unavailable or request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/sim/fault:
    post:
      tags:
      - simulator
      summary: |-
        Inject a fault into the built-in simulator (`serve --sim` only): rehearse what the robot and
        the operator links do when a drive drops off the bus, a motor overheats, the body is pushed
        or the toes slip. The supervisor reacts as it would on the robot; watch `/events`.
      operationId: sim_fault
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/SimFault'
        required: true
      responses:
        '200':
          description: Injected
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SimFaultReply'
        '400':
          description: Malformed JSON or wrong content type
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '404':
          description: A bus the simulator does not have
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: Not running on the built-in simulator
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          description: Body larger than http.max_body_bytes
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: Unknown fault, out-of-range value or invalid body
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/recording:
    get:
      tags:
      - recording
      summary: |-
        The running recording's file, size, message count and drops; or the last one's, with
        `recording: false`.
      operationId: recording_status
      responses:
        '200':
          description: Recording status
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/RecordingStatus'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: This server has no recorder
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
    post:
      tags:
      - recording
      summary: |-
        Start an MCAP recording (every control cycle's observation, targets and telemetry, every
        command and event, the raw CAN frames; open it in Foxglove) or stop the running one.
      operationId: recording_control
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/RecordingRequest'
        required: true
      responses:
        '200':
          description: Started or stopped; the recording's status
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/RecordingStatus'
        '400':
          description: Malformed JSON or wrong content type
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: Already recording, not recording, the file exists, no `record.dir` configured, no recorder, or a stop that names a file
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          description: Body larger than http.max_body_bytes
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: A file name that is not a plain `.mcap` name, or invalid body
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '500':
          description: The file could not be created or finished
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/telemetry:
    get:
      tags:
      - status
      summary: |-
        Live telemetry as server-sent events: each `snapshot` event's data is one compact JSON
        `Snapshot`, its id the loop cycle.
      operationId: telemetry
      parameters:
      - name: rate_hz
        in: query
        description: Events per second, 1–50 (default 10).
        required: false
        schema:
          type: integer
          format: int32
          default: 10
          maximum: 50
          minimum: 1
      responses:
        '200':
          description: text/event-stream; every `data:` line is a JSON Snapshot
          content:
            text/event-stream:
              schema:
                type: string
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: rate_hz outside 1..50 or not an integer
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: The control loop has stopped, or the request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/params:
    get:
      tags:
      - params
      summary: The tunable parameters with their current values and ranges.
      operationId: get_params
      responses:
        '200':
          description: All parameters
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ParamsResponse'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
    patch:
      tags:
      - params
      summary: Change parameters (validated; all or nothing), the same values as MAVLink PARAM_SET.
      operationId: patch_params
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/ParamChanges'
        required: true
      responses:
        '200':
          description: Applied; all parameters after the change
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ParamsResponse'
        '400':
          description: Malformed JSON or wrong content type
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '409':
          description: Each value is valid but the set conflicts with the current configuration (e.g. RS_REENG_TQ must exceed RS_CONV_TQ), or the supervisor refused it in the current state
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          description: Body larger than http.max_body_bytes
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: No parameter given, unknown name, value out of range or not a number
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Control loop unavailable or request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /api/v1/events:
    get:
      tags:
      - status
      summary: Recent supervisor events (transitions, faults, failsafes), newest last.
      operationId: events
      parameters:
      - name: since
        in: query
        description: |-
          Only events with an id greater than this. (Signed so the accepted range is exactly
          the spec's int64 with minimum 0; negative values are refused with 422.)
        required: false
        schema:
          type: integer
          format: int64
          minimum: 0
      responses:
        '200':
          description: Events with id > since, oldest first
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/EventsResponse'
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '422':
          description: since is not a non-negative integer
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /healthz:
    get:
      tags:
      - ops
      summary: |-
        Liveness probe; never requires the token. Live means the control loop is cycling: its
        cycle counter moved during the request (within a few control periods).
      operationId: healthz
      responses:
        '200':
          description: The control loop is cycling
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HealthResponse'
        '503':
          description: The control loop has stopped or is stalled (the reason is in the message)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
      security:
      - {}
  /readyz:
    get:
      tags:
      - ops
      summary: |-
        Readiness probe for orchestrators; never requires the token. Ready means live (see
        `/healthz`), past start-up and every drive online: the robot can take commands.
      operationId: readyz
      responses:
        '200':
          description: Live, started and every drive online
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ReadyResponse'
        '503':
          description: 'Not ready: loop stalled or stopped, still starting, or drives offline (the reason is in the message)'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
      security:
      - {}
  /metrics:
    get:
      tags:
      - ops
      summary: |-
        Prometheus text exposition: loop timing, power, per-leg temperature/current/online, CAN
        counters and HTTP requests.
      operationId: metrics
      responses:
        '200':
          description: Prometheus text format 0.0.4
          content:
            text/plain:
              schema:
                type: string
        '401':
          description: Missing or wrong bearer token
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: Request timed out
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
  /:
    get:
      tags:
      - dashboard
      summary: |-
        The live dashboard: a page plotting `/api/v1/telemetry` with buttons for the commands. Its
        assets (`/dashboard/…`) are served with it; none of them needs the token, which the page
        asks for and sends on every API call.
      operationId: index
      responses:
        '200':
          description: The dashboard page
          content:
            text/html:
              schema:
                type: string
      security:
      - {}
components:
  schemas:
    ArmRequest:
      type: object
      description: '`PUT /arm` body.'
      required:
      - armed
      properties:
        armed:
          type: boolean
          description: '`true` puts the axes in closed loop, `false` idles them.'
      additionalProperties: false
    Attitude:
      type: object
      description: |-
        Body attitude relative to gravity, rad, in the aviation sense MAVLink's ATTITUDE uses:
        `pitch_rad` positive nose up, `roll_rad` positive right side down, `yaw_rad` heading.
      required:
      - roll_rad
      - pitch_rad
      - yaw_rad
      properties:
        roll_rad:
          type: number
          format: double
        pitch_rad:
          type: number
          format: double
        yaw_rad:
          type: number
          format: double
    BehaviorKind:
      type: string
      description: The five behaviors (sit is the start state; stand is the open-loop baseline).
      enum:
      - sit
      - stand
      - reactive_stand
      - walk
      - reactive_walk
    BehaviorRequest:
      type: object
      description: '`PUT /behavior` body.'
      required:
      - behavior
      properties:
        behavior:
          $ref: '#/components/schemas/BehaviorKind'
      additionalProperties: false
    BusStats:
      type: object
      description: 'One CAN bus (`legs[k].bus`): its legs, link and counters.'
      required:
      - bus
      - legs
      - interface
      - connected
      - bus_load
      - frames_sent
      - frames_received
      - timeouts
      - send_errors
      properties:
        bus:
          type: string
          description: Bus name, e.g. `can1`.
        legs:
          type: array
          items:
            type: integer
            minimum: 0
          description: Indices of the legs on it.
        interface:
          type: string
          description: Its transport, e.g. `socketcand://127.0.0.1:29536/can1`.
        connected:
          type: boolean
          description: Frames can flow on this bus now.
        bus_load:
          type: number
          format: double
          description: Worst-case load of this bus's configured traffic, fraction of the bitrate.
        frames_sent:
          type: integer
          format: int64
          minimum: 0
        frames_received:
          type: integer
          format: int64
          minimum: 0
        timeouts:
          type: integer
          format: int64
          description: Online → offline transitions of this bus's axes.
          minimum: 0
        send_errors:
          type: integer
          format: int64
          minimum: 0
        last_error:
          type:
          - string
          - 'null'
          description: The most recent link problem of this bus, in words (kept after recovery).
    CalibrateRequest:
      type: object
      description: '`POST /calibrate` body.'
      required:
      - angle_rad
      properties:
        angle_rad:
          type: number
          format: double
          description: The angle every leg is held at right now, rad (0 = toes straight down; positive swings the toe forward). Within ±π.
          maximum: 3.141592653589793
          minimum: -3.141592653589793
      additionalProperties: false
    CanStats:
      type: object
      description: 'CAN counters: the whole robot (every bus summed) and each bus.'
      required:
      - interface
      - frames_sent
      - frames_received
      - malformed
      - unknown_ids
      - timeouts
      - send_errors
      - bus_load
      - connected
      - error_frames
      - buses
      properties:
        interface:
          type: string
          description: Every bus's transport, joined by `, ` (one unless the legs are split).
        frames_sent:
          type: integer
          format: int64
          minimum: 0
        frames_received:
          type: integer
          format: int64
          minimum: 0
        malformed:
          type: integer
          format: int64
          minimum: 0
        unknown_ids:
          type: integer
          format: int64
          minimum: 0
        timeouts:
          type: integer
          format: int64
          minimum: 0
        send_errors:
          type: integer
          format: int64
          minimum: 0
        bus_load:
          type: number
          format: double
          description: |-
            Worst-case bus load of the configured traffic on the most loaded bus, fraction of the
            bitrate.
        connected:
          type: boolean
          description: |-
            Frames can flow on every bus: the socketcand link is up / the SocketCAN controller is not bus-off
            (always true for sim).
        error_frames:
          type: integer
          format: int64
          description: |-
            Error frames reported by the CAN controller (SocketCAN: bus errors, error-passive,
            bus-off, restarts).
          minimum: 0
        last_error:
          type:
          - string
          - 'null'
          description: The most recent link problem, in words (kept after recovery).
        buses:
          type: array
          items:
            $ref: '#/components/schemas/BusStats'
          description: Each bus, in the order of the legs' first appearance.
    ErrorBody:
      type: object
      description: The body of every error response.
      required:
      - error
      - message
      properties:
        error:
          type: string
          description: Machine-readable code, e.g. `denied`, `invalid_value`, `unauthorized`.
          example: denied
        message:
          type: string
          description: 'Human-readable reason (for refusals: the supervisor''s reason).'
          example: 'arm first: the robot is disarmed'
    Event:
      type: object
      description: A supervisor event (transition, fault, failsafe, convergence…). Ids increase by one.
      required:
      - id
      - time_s
      - severity
      - text
      properties:
        id:
          type: integer
          format: int64
          minimum: 0
        time_s:
          type: number
          format: double
        severity:
          $ref: '#/components/schemas/Severity'
          description: '`info`, `warning`, `critical` or `emergency`.'
        text:
          type: string
    EventsResponse:
      type: object
      description: '`GET /events` response.'
      required:
      - events
      properties:
        events:
          type: array
          items:
            $ref: '#/components/schemas/Event'
          description: Recent supervisor events, oldest first (newest last).
    GcsLinkState:
      type: object
      description: Ground-station link state as the MAVLink endpoint sees it.
      required:
      - connected
      - stations
      - failsafe_active
      properties:
        connected:
          type: boolean
          description: |-
            The ground station (`mavlink.gcs_system_id`, `mavlink.extra_gcs_system_ids`, MAV_TYPE_GCS)
            is in the table and the failsafe has not fired since its last heartbeat.
        stations:
          type: integer
          format: int32
          description: 'Stations currently in the table: every node heard, ground station or not.'
          minimum: 0
        last_heartbeat_age_s:
          type:
          - number
          - 'null'
          format: double
          description: |-
            Age of the newest ground-station heartbeat, s (other nodes' heartbeats do not count);
            `None` if none was ever seen.
        failsafe_active:
          type: boolean
          description: The failsafe fired and has not been cleared by a new heartbeat.
    HealthResponse:
      type: object
      description: '`GET /healthz` response.'
      required:
      - status
      - state
      - cycles
      properties:
        status:
          type: string
          description: '`ok`: the control loop completed a cycle during this request.'
        state:
          $ref: '#/components/schemas/SystemState'
        cycles:
          type: integer
          format: int64
          description: The loop's cycle counter as seen by this check.
          minimum: 0
    ImuFreshness:
      type: string
      description: How current the attitude is (`imu.stale_s`, `imu.lost_s`).
      enum:
      - fresh
      - stale
      - lost
    ImuStatus:
      type: object
      description: The IMU as the snapshot reports it.
      required:
      - source
      - freshness
      - roll_rate_rad_s
      - pitch_rate_rad_s
      - tilt_clock_factor
      properties:
        source:
          type: string
          description: '`imu.source` as configured (`none`, `sim`, `mavlink:…`).'
        freshness:
          $ref: '#/components/schemas/ImuFreshness'
          description: fresh, stale or lost (always lost with `imu.source = "none"`).
        age_s:
          type:
          - number
          - 'null'
          format: double
          description: Age of the latest sample, s; `None` before the first.
        roll_rate_rad_s:
          type: number
          format: double
          description: Body roll and pitch rates of the latest sample, rad/s (0 when the source sends none).
        pitch_rate_rad_s:
          type: number
          format: double
        tilt_rad:
          type:
          - number
          - 'null'
          format: double
          description: Body tilt from upright (the angle between the body's up axis and the vertical), rad.
        tilt_clock_factor:
          type: number
          format: double
          description: 'The walks'' tilt guard: clock factor now (1 = not slowing).'
    LegSnapshot:
      type: object
      description: One leg.
      required:
      - index
      - name
      - angle_rad
      - target_angle_rad
      - velocity_rad_s
      - torque_nm
      - current_a
      - copper_loss_w
      - copper_energy_j
      - winding_temp_c
      - temp_source
      - current_limit_a
      - limp
      - online
      - bus
      - axis_state
      - axis_errors
      properties:
        index:
          type: integer
          minimum: 0
        name:
          type: string
        angle_rad:
          type: number
          format: double
          description: Measured leg angle, rad (0 straight down, + toe forward).
        target_angle_rad:
          type: number
          format: double
          description: Commanded leg angle, rad.
        velocity_rad_s:
          type: number
          format: double
        torque_nm:
          type: number
          format: double
          description: Motor torque on the leg in the +θ direction, N·m (Iq·Kt·N·direction, filtered).
        current_a:
          type: number
          format: double
          description: Measured Iq, A.
        copper_loss_w:
          type: number
          format: double
        copper_energy_j:
          type: number
          format: double
        winding_temp_c:
          type: number
          format: double
        temp_source:
          type: string
          description: '`"drive"` when the drive reports a motor temperature, `"model"` for the thermal estimate.'
        current_limit_a:
          type: number
          format: double
          description: |-
            The current limit this axis holds now, A: the thermal budget (what, held for
            `safety.thermal_horizon_s`, keeps the winding below the warning level), the derated
            drive limit, or 0 while limp.
        limp:
          type: boolean
          description: 'The winding is at its thermal limit: the axis carries no current until it cools.'
        online:
          type: boolean
        bus:
          type: string
          description: The CAN bus this leg's drive is on (`legs[k].bus`, e.g. `can0`).
        axis_state:
          type: string
          description: ODrive axis state name, e.g. `CLOSED_LOOP_CONTROL`.
        axis_errors:
          type: array
          items:
            type: string
          description: Active axis error names.
    LoopStats:
      type: object
      description: Control-loop timing.
      required:
      - rate_hz
      - cycles
      - overruns
      - cycle_time_us
      - cycle_time_us_p50
      - cycle_time_us_p99
      properties:
        rate_hz:
          type: number
          format: double
        cycles:
          type: integer
          format: int64
          minimum: 0
        overruns:
          type: integer
          format: int64
          minimum: 0
        cycle_time_us:
          type: number
          format: double
          description: Compute time of the last cycle, µs.
        cycle_time_us_p50:
          type: number
          format: double
          description: Median and p99 compute time over the last few seconds, µs.
        cycle_time_us_p99:
          type: number
          format: double
    ParamChanges:
      type: object
      description: 'Parameter name → new value (same names and values as the MAVLink PARAM protocol). All or nothing: one invalid entry refuses the whole change.'
      properties:
        RS_K_MEAN:
          type: number
          description: 'κ_m: the reactive stand''s mean-torque gain (reactive_stand.k_mean) [(rad/s)/(N·m)]'
          maximum: 10
          minimum: 0
        RS_K_DIFF:
          type: number
          description: 'κ_d: the reactive stand''s difference-torque gain (reactive_stand.k_diff) [(rad/s)/(N·m)]'
          maximum: 10
          minimum: 0
        RS_RATE_MAX:
          type: number
          description: 'κ_σ: the reactive stand''s per-leg rate limit (reactive_stand.rate_max_rad_s) [rad/s]'
          maximum: 10
          minimum: 0.001
        RS_FILT_TAU:
          type: number
          description: Time constant of the reactive stand's low-pass filter on the measured torques (reactive_stand.filter_tau_s) [s]
          maximum: 10
          minimum: 0.001
        RS_CONV_TQ:
          type: number
          description: 'Convergence threshold: the reactive stand has converged when every filtered |τ_k| (at the leg) is below this … (reactive_stand.converge_torque_nm) [N·m]'
          maximum: 10
          minimum: 0.001
        RS_REENG_TQ:
          type: number
          description: 'Re-engagement threshold: after convergence, the reactive stand re-engages when any filtered |τ_k| exceeds this (reactive_stand.reengage_torque_nm) [N·m]'
          maximum: 20
          minimum: 0.002
        RW_K_PHASE:
          type: number
          description: κ_d of eq (reactive_walk.k_phase) [(rad/s)/(N·m)]
          maximum: 10
          minimum: 0
        RW_MAX_OFS:
          type: number
          description: Bound on each leg's phase-offset adaptation (reactive_walk.max_offset_rad) [rad]
          maximum: 1
          minimum: 0
        WALK_PERIOD:
          type: number
          description: 't_c: the Buehler clock''s stride period at full speed (walk.period_s) [s]'
          maximum: 10
          minimum: 0.1
        WALK_DUTY:
          type: number
          description: 'd: the fraction of the period a leg is in stance (walk.duty)'
          maximum: 0.95
          minimum: 0.05
        WALK_SWEEP:
          type: number
          description: 'φ_s: the stance sweep angle (walk.sweep_rad) [rad]'
          maximum: 3.1415
          minimum: 0
        WALK_OFFSET:
          type: number
          description: 'φ_0: the stance centre (offset) (walk.offset_rad) [rad]'
          maximum: 0.5236
          minimum: -0.5236
        WALK_TURN_GAIN:
          type: number
          description: Sweep change per unit turn command, as a fraction of φ_s (left/right differential) (walk.turn_gain)
          maximum: 1
          minimum: 0
        STAND_ANGLE:
          type: number
          description: The open-loop stand's target leg angle, for every leg (stand.angle_rad) [rad]
          maximum: 0.5236
          minimum: -0.5236
        STAND_TIME:
          type: number
          description: The open-loop stand's time to reach it from the current pose (stand.duration_s) [s]
          maximum: 60
          minimum: 0.05
        FS_GCS_TIMEOUT:
          type: number
          description: 'FS_GCS_TIMEOUT: ground-station heartbeat loss while walking → pause-and-stand (mavlink.gcs_timeout_s) [s]'
          maximum: 600
          minimum: 0.5
        TEMP_WARN_FRAC:
          type: number
          description: Warn (and start derating) at this fraction of `motor.max_temp_c` (safety.temp_warn_fraction)
          maximum: 0.99
          minimum: 0.1
        LEG_RATE_MAX:
          type: number
          description: Fastest commanded leg motion (the safety stage's rate limit on targets) (safety.max_leg_rate_rad_s) [rad/s]
          maximum: 100
          minimum: 0.1
      additionalProperties: false
      minProperties: 1
    ParamValue:
      type: object
      description: One tunable parameter's current value (this module's table, at its live value).
      required:
      - name
      - value
      - min
      - max
      - unit
      - description
      properties:
        name:
          type: string
          description: MAVLink-compatible name, ≤ 16 characters, e.g. `RS_K_MEAN`.
        value:
          type: number
          format: double
        min:
          type: number
          format: double
        max:
          type: number
          format: double
        unit:
          type: string
        description:
          type: string
    ParamsResponse:
      type: object
      description: '`GET|PATCH /params` response.'
      required:
      - params
      properties:
        params:
          type: array
          items:
            $ref: '#/components/schemas/ParamValue'
    PowerSnapshot:
      type: object
      description: Whole-robot power and energy.
      required:
      - copper_loss_w
      - copper_loss_w_avg
      - electrical_w
      - bus_voltage_v
      - bus_current_a
      - energy_j
      - copper_energy_j
      - charge_c
      properties:
        copper_loss_w:
          type: number
          format: double
          description: Σ Iq²·R over the six motors now, W (the paper's static cost; no three-phase factor).
        copper_loss_w_avg:
          type: number
          format: double
          description: The same, averaged over the last 1 s, W.
        electrical_w:
          type: number
          format: double
          description: Electrical power from the drives' bus readings, Σ V·I, W.
        bus_voltage_v:
          type: number
          format: double
          description: Mean bus voltage reported by the online drives, V.
        bus_current_a:
          type: number
          format: double
          description: Σ bus current of the drives, A.
        energy_j:
          type: number
          format: double
          description: Electrical energy since start, J.
        copper_energy_j:
          type: number
          format: double
          description: Copper-loss energy since start, J.
        charge_c:
          type: number
          format: double
          description: Charge drawn since start, C.
    ReactiveStatus:
      type: object
      description: Reactive-stand progress.
      required:
      - converged
      - reengagements
      - backoffs
      properties:
        converged:
          type: boolean
        converge_time_s:
          type:
          - number
          - 'null'
          format: double
          description: Time from (re-)engagement to convergence, s.
        reengagements:
          type: integer
          format: int32
          description: Number of automatic re-engagements after a disturbance.
          minimum: 0
        backoffs:
          type: integer
          format: int32
          description: |-
            Times the guard backed off (cost rose above its value at engagement, or a growing
            oscillation) and halved the gains; the events say why.
          minimum: 0
    ReadyResponse:
      type: object
      description: '`GET /readyz` response.'
      required:
      - status
      - state
      properties:
        status:
          type: string
          description: '`ready`: the loop is cycling, start-up is over and every drive answers.'
        state:
          $ref: '#/components/schemas/SystemState'
    RecordingAction:
      type: string
      description: What to do.
      enum:
      - start
      - stop
    RecordingRequest:
      type: object
      description: '`POST /recording` body.'
      required:
      - action
      properties:
        action:
          $ref: '#/components/schemas/RecordingAction'
        file:
          type:
          - string
          - 'null'
          description: |-
            `start`: a file name inside `record.dir` (letters, digits, `.`, `_`, `-`, ending in
            `.mcap`; never a path). Omitted: `hexd-<unix seconds>.mcap`.
          maxLength: 128
          pattern: ^[A-Za-z0-9_-][A-Za-z0-9._-]{0,122}\.mcap$
      additionalProperties: false
    RecordingStatus:
      type: object
      description: Final or current numbers of a recording (`GET /api/v1/recording`).
      required:
      - recording
      - bytes
      - messages
      - dropped
      properties:
        recording:
          type: boolean
          description: A recording is running.
        file:
          type:
          - string
          - 'null'
          description: The file being (or last) written.
        bytes:
          type: integer
          format: int64
          description: Bytes written so far.
          minimum: 0
        messages:
          type: integer
          format: int64
          description: MCAP messages written so far.
          minimum: 0
        dropped:
          type: integer
          format: int64
          description: Records dropped because the writer was behind (the control loop never waits for it).
          minimum: 0
        error:
          type:
          - string
          - 'null'
          description: Why the writer stopped early, if it did (disk full …).
    Severity:
      type: string
      enum:
      - info
      - warning
      - critical
      - emergency
    SimFault:
      oneOf:
      - type: object
        description: |-
          Take a leg's drive off the bus (`offline: true`: it neither sends nor hears frames, as
          with a loose CAN wire) or put it back.
        required:
        - leg
        - offline
        - fault
        properties:
          leg:
            type: integer
            format: int32
            maximum: 5
            minimum: 0
          offline:
            type: boolean
          fault:
            type: string
            enum:
            - offline
      - type: object
        description: Raise ODrive axis error bits on a leg's drive (it disarms, as on a firmware fault).
        required:
        - leg
        - bits
        - fault
        properties:
          leg:
            type: integer
            format: int32
            maximum: 5
            minimum: 0
          bits:
            type: integer
            format: int32
            maximum: 2147483647
            minimum: 1
          fault:
            type: string
            enum:
            - axis_error
      - type: object
        description: Heat a leg's motor winding at once, K.
        required:
        - leg
        - delta_k
        - fault
        properties:
          leg:
            type: integer
            format: int32
            maximum: 5
            minimum: 0
          delta_k:
            type: number
            format: double
            maximum: 200
            minimum: 0
          fault:
            type: string
            enum:
            - heat
      - type: object
        description: Push the body with a world-frame force (x forward, y left, z up) for a while.
        required:
        - force_x_n
        - force_y_n
        - force_z_n
        - duration_s
        - fault
        properties:
          force_x_n:
            type: number
            format: double
            maximum: 300
            minimum: -300
          force_y_n:
            type: number
            format: double
            maximum: 300
            minimum: -300
          force_z_n:
            type: number
            format: double
            maximum: 300
            minimum: -300
          duration_s:
            type: number
            format: double
            maximum: 10
            minimum: 0.01
          fault:
            type: string
            enum:
            - push
      - type: object
        description: Lose this fraction of the frames the drives send and receive.
        required:
        - fraction
        - fault
        properties:
          fraction:
            type: number
            format: double
            maximum: 1
            minimum: 0
          fault:
            type: string
            enum:
            - drop_frames
      - type: object
        description: 'Change the toe/ground friction coefficient (small: the toes slip).'
        required:
        - mu
        - fault
        properties:
          mu:
            type: number
            format: double
            maximum: 2
            minimum: 0.05
          fault:
            type: string
            enum:
            - friction
      - type: object
        description: |-
          Take a whole CAN bus down (`down: true`: a cut cable, a controller gone bus-off — every
          frame on it is lost and hexd's transport reports the link down) or bring it back. `bus`
          is a bus name, `legs[k].bus` (`can0` unless the legs are split).
        required:
        - bus
        - down
        - fault
        properties:
          bus:
            type: string
            maxLength: 15
          down:
            type: boolean
          fault:
            type: string
            enum:
            - bus_down
      - type: object
        description: |-
          Put every drive back on the bus, every bus up, and stop dropping frames (one-shot faults
          stay done).
        required:
        - fault
        properties:
          fault:
            type: string
            enum:
            - clear
      description: |-
        `POST /sim/fault` body: one fault for the built-in simulator (`serve --sim` only), so an
        operator can rehearse the failsafes and a researcher can script disturbances. (Unlike the
        other bodies, fields beyond a variant's own are ignored, not refused: OpenAPI cannot say
        "no other properties" per variant of a tagged union, and the spec must not promise less
        than the server accepts.)
    SimFaultReply:
      type: object
      description: '`POST /sim/fault` answer.'
      required:
      - applied
      properties:
        applied:
          type: string
          description: What was injected, in words.
    Snapshot:
      type: object
      description: Everything the links report, published once per control cycle.
      required:
      - time_s
      - state
      - behavior
      - armed
      - armable
      - paused
      - faults
      - warnings
      - over_temp_warning
      - walk_speed
      - walk_turn
      - reactive
      - walking
      - stall_releases
      - power
      - legs
      - imu
      - gcs
      - loop
      - can
      properties:
        time_s:
          type: number
          format: double
          description: Loop time, s (simulated time in lockstep).
        state:
          $ref: '#/components/schemas/SystemState'
        behavior:
          $ref: '#/components/schemas/BehaviorKind'
        armed:
          type: boolean
        armable:
          type: boolean
          description: |-
            An arm command would be accepted now (armed included): the supervisor's own pre-arm
            check (drives online without axis errors, no winding at T_max, not starting, not in
            fault, no calibration settling). MAVLink reports it as SYS_STATUS PREARM_CHECK.
        paused:
          type: boolean
        paused_behavior:
          oneOf:
          - $ref: '#/components/schemas/BehaviorKind'
            description: The walk behavior a pause will resume.
          - type: 'null'
        faults:
          type: array
          items:
            type: string
          description: Active faults, human readable.
        warnings:
          type: array
          items:
            type: string
          description: Active warnings (e.g. over-temperature at 80 % of T_max).
        over_temp_warning:
          type: boolean
          description: A motor is above the warning temperature.
        walk_speed:
          type: number
          format: double
          description: |-
            Current walk command after ramping, in the command's units (−1..1): the speed command
            whose clock rate the walk runs at now (it ramps up from 0 at start, brakes to 0 on stop,
            and reads lower while heat slows the walk). 0 while turning in place.
        walk_turn:
          type: number
          format: double
          description: |-
            Current turn command after ramping (−1..1). Turning in place, the ramped turn whose clock
            rate the sides run at.
        reactive:
          $ref: '#/components/schemas/ReactiveStatus'
        walking:
          $ref: '#/components/schemas/WalkingStatus'
          description: The walks' compliant tracking (`walk.tracking = "compliant"`).
        stall_releases:
          type: integer
          format: int32
          description: |-
            Times a leg stalled at its current limit and let go (every behavior; the current
            guard's count since start).
          minimum: 0
        power:
          $ref: '#/components/schemas/PowerSnapshot'
        legs:
          type: array
          items:
            $ref: '#/components/schemas/LegSnapshot'
        attitude:
          oneOf:
          - $ref: '#/components/schemas/Attitude'
            description: |-
              Body attitude from the IMU (`imu.source`) while it is fresh or stale; `None` without an
              IMU or when it is lost.
          - type: 'null'
        imu:
          $ref: '#/components/schemas/ImuStatus'
          description: The attitude source and how current it is.
        gcs:
          $ref: '#/components/schemas/GcsLinkState'
        loop:
          $ref: '#/components/schemas/LoopStats'
        can:
          $ref: '#/components/schemas/CanStats'
    SystemState:
      type: string
      description: Supervisor top-level state.
      enum:
      - starting
      - standby
      - active
      - fault
    WalkRequest:
      type: object
      description: '`PUT /walk` body.'
      required:
      - speed
      - turn
      properties:
        speed:
          type: number
          format: double
          description: Forward speed as a fraction of full speed; negative walks backward.
          maximum: 1
          minimum: -1
        turn:
          type: number
          format: double
          description: |-
            Turn rate as a fraction of the maximum; positive turns left. With speed 0 the robot
            turns in place (the two sides' legs run in opposite directions, at the clock rate |turn|
            would give as a speed).
          maximum: 1
          minimum: -1
      additionalProperties: false
    WalkingStatus:
      type: object
      description: What the walks' compliant tracking is doing (zeros and 1s when not walking compliantly).
      required:
      - stalls
      - yielding_legs
      - heat_speed_factor
      - stall_clock_factor
      properties:
        stalls:
          type: integer
          format: int32
          description: Stalls detected since the walk started (a leg near its current limit, behind its clock).
          minimum: 0
        last_stall:
          type:
          - string
          - 'null'
          description: The latest stall, in words.
        yielding_legs:
          type: array
          items:
            type: integer
            minimum: 0
          description: Indices of the legs yielding now (bounded demand until they catch up with their clock).
        heat_speed_factor:
          type: number
          format: double
          description: Speed factor the hottest winding imposes now (1 = full speed).
        stall_clock_factor:
          type: number
          format: double
          description: Clock-rate factor a yielding leg imposes now (1 = none).
  securitySchemes:
    bearer_token:
      type: http
      scheme: bearer
      description: 'Required on every route but /healthz, /readyz and the dashboard (`/` and its assets under `/dashboard/`) when `http.token` is set (`Authorization: Bearer <token>`).'
security:
- bearer_token: []
tags:
- name: status
  description: Robot state and live telemetry
- name: commands
  description: Operator commands, checked by the supervisor
- name: params
  description: Tunable parameters (shared with MAVLink)
- name: ops
  description: Liveness, readiness and Prometheus metrics
- name: dashboard
  description: The live dashboard page (open; its API calls need the token)
- name: recording
  description: MCAP recordings for Foxglove (files only inside `record.dir`)
- name: simulator
  description: Fault injection into the built-in simulator (serve --sim only)
